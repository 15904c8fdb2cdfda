# A field for the paper's simulation (section 4: "nine obstacles of different shapes randomly distributed
# in the field. The robot needs to move from the lower left corner to the upper right corner"), drawn by
# hand: the paper gives no coordinates and no scale (the 5 x 5 m field and the 45 deg start heading are the
# project's choices, docs/design.md 5.14). The straight line from start to goal is blocked,
# rectangles with sharp corners stand near the route (Fig. 7's collision is the robot's contour meeting an
# obstacle while its centre stays clear), and a route for the body's turning circle with a 10 cm margin
# exists. `scenario="paper-random"` draws the same description at random per seed.
name: paper
field: {width: 5.0, height: 5.0}
start: {x: 0.5, y: 0.5, heading_deg: 45}
goal: {x: 4.5, y: 4.5}
obstacles:
  - {type: circle, center: [1.35, 1.45], radius: 0.30}
  - {type: rectangle, center: [2.45, 2.35], size: [1.00, 0.45], angle_deg: -40}
  - {type: polygon, vertices: [[3.05, 0.75], [3.95, 0.95], [3.40, 1.70]]}
  - {type: rectangle, center: [0.95, 3.05], size: [0.90, 0.35], angle_deg: 20}
  - {type: circle, center: [3.55, 3.50], radius: 0.38}
  - {type: polygon, vertices: [[1.85, 3.85], [2.45, 3.70], [2.70, 4.20], [2.25, 4.60], [1.75, 4.35]]}
  - {type: rectangle, center: [4.30, 2.30], size: [0.30, 1.00], angle_deg: 0}
  - {type: circle, center: [2.30, 0.95], radius: 0.22}
  - {type: polygon, vertices: [[3.95, 4.00], [4.65, 3.85], [4.30, 3.35]]}
