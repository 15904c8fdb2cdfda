# The paper's real-robot experiment (section 5.2: "The initial motion direction of the UGV was set as a
# constant 90°"): hold a heading of 90 deg (straight up the field) with the compass instead of reaching a
# point; success, the project's reading, is reaching the far side.
scenario: paper
goal_mode: heading
goal_heading_deg: 90.0
