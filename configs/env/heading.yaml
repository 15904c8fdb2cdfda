# The paper's real-robot experiment (section 5.2): hold a constant heading of 90 deg (straight up the field)
# with the compass instead of reaching a point; success is reaching the far side.
scenario: paper
goal_mode: heading
goal_heading_deg: 90.0
