# The behaviour-fusion FNN: its written design, which is also its initial parameters (fnn_torch.behaviour).
#
# Why it exists: the paper's 160 rules average "turn away" with "turn toward the goal", so an obstacle
# ahead and a goal behind it cancel to "straight on" (docs/design.md 5.11). This design keeps the paper's inputs,
# fuzzy sets and zero-order TSK rules but fuses three behaviours by priority instead of averaging them:
#   1. goal: turn toward the goal, but only into sectors seen free (a 40 deg turn needs the front-side
#      reading far and the side not near; an 80 deg turn also needs the side far); otherwise go straight
#      on along the obstacle;
#   2. avoid: takes over as the front and front-side readings grow near (activation = fuzzy OR of their
#      nearness); an obstacle straight ahead, or a gap too narrow to turn in, makes it pick one side
#      decisively (the "side" set below), a front-side obstacle makes it veer away;
#   3. keep: takes over when a side reading is very near: veer away, since turning toward it in place
#      would sweep a corner of the body into it.
# Each behaviour's rules are normalised on their own (Eq. 12) and a behaviour blends over what came before
# it: y = (1 - a) * y_before + a * y_behaviour.
#
# Units: distances in cm (the observation's d1..d5, clipped to 0..100), bearings and outputs in degrees,
# negative = left. Parameters are initial values; train-fnn tunes them (anchored to these).
format: fnn_torch.BehaviourFusionFNN/1

# Distance sets per sensor group. near: 1 below centre, falling to 0 at centre + width (Eq. 8);
# far: 0 below centre - width, rising to 1 at centre (Eq. 9).
memberships:
  side:   # d1, d5: the body side is 13 cm from the centre and its corners sweep 19.1 cm when turning
    N: {shape: near, centre: 9.0, width: 25.0}
    F: {shape: far, centre: 78.0, width: 30.0}
    VN: {shape: near, centre: 5.0, width: 15.0}
  mid:    # d2, d4: at 45 deg an obstacle that the front corner will meet reads about 1.4x farther
    N: {shape: near, centre: 20.0, width: 42.0}
    F: {shape: far, centre: 56.0, width: 24.0}
  front:  # d3
    N: {shape: near, centre: 24.0, width: 35.0}
  memory: # the steering memory m [deg] (below): TL = the robot has just been turning left, TR = right
    TL: {shape: near, centre: -20.0, width: 15.0}
    TR: {shape: far, centre: 20.0, width: 15.0}
groups: {d1: side, d2: mid, d3: front, d4: mid, d5: side}

# The steering memory m, the controller's one state: m_k = decay * m_(k-1) + (1 - decay) * TG_(k-1) [deg],
# an exponential average of the recent deflections (0 at an episode start). After an avoiding turn the
# sensors look away from what was avoided, so a sector that reads free may not be; the memory keeps the
# goal behaviour from turning straight back into it ("memory is TR" blocks goal turns to the left, and
# the other way round) and keeps the side choice of an avoidance manoeuvre.
memory_decay: 0.75

# Bearing sets (Eq. 10, half-width sigma): the paper's Table 2 values.
bearing: {L: -80.0, LF: -40.0, FR: 0.0, RF: 40.0, R: 80.0, width: 40.0}

# "side is L" (pass the obstacle on the left) = ramp(steepness * (free_gain * (d1 + d2 - d4 - d5) / 100
#   - goal_gain * theta / 80 + bias - memory_gain * clip(m / avoid_front, -1, 1))); "side is R" = 1 - L,
# where ramp(z) = clip(0.5 + z / 4, 0, 1), a linear ramp with the logistic's slope at the tie.
# More free space on a side, the goal on that side, and the previous turn's direction all pull toward it;
# the memory term keeps a manoeuvre going the way it started instead of dithering; on a tie the bias
# picks the right, as the paper's rule base does for a goal straight ahead.
side_choice: {steepness: 10.0, free_gain: 3.6, goal_gain: 2.5, bias: -0.87, memory_gain: 2.7}

# Output singletons [deg].
outputs: {straight: 0.0, goal_mid: 40.0, goal_wide: 80.0, avoid_front: 58.0, avoid_side: 45.0, keep: 36.0}

behaviours:
  - name: goal
    rules:
      - IF theta is FR THEN straight
      - IF theta is LF AND d2 is F AND d1 is not N AND memory is not TR THEN -goal_mid
      - IF theta is LF AND d2 is not F THEN straight
      - IF theta is LF AND d2 is F AND d1 is N THEN straight
      - IF theta is L AND d1 is F AND d2 is F AND memory is not TR THEN -goal_wide
      - IF theta is L AND d1 is not F AND d2 is F AND memory is not TR THEN -goal_mid
      - IF theta is L AND d2 is not F THEN straight
      - IF theta is RF AND d4 is F AND d5 is not N AND memory is not TL THEN goal_mid
      - IF theta is RF AND d4 is not F THEN straight
      - IF theta is RF AND d4 is F AND d5 is N THEN straight
      - IF theta is R AND d5 is F AND d4 is F AND memory is not TL THEN goal_wide
      - IF theta is R AND d5 is not F AND d4 is F AND memory is not TL THEN goal_mid
      - IF theta is R AND d4 is not F THEN straight
      - IF theta is L AND memory is TR THEN straight
      - IF theta is LF AND memory is TR THEN straight
      - IF theta is R AND memory is TL THEN straight
      - IF theta is RF AND memory is TL THEN straight
  - name: avoid
    activation: [d2 is N, d3 is N, d4 is N]
    rules:
      - IF d3 is N AND side is L THEN -avoid_front
      - IF d3 is N AND side is R THEN avoid_front
      - IF d3 is not N AND d2 is N AND d4 is N AND side is L THEN -avoid_front
      - IF d3 is not N AND d2 is N AND d4 is N AND side is R THEN avoid_front
      - IF d3 is not N AND d2 is N AND d4 is not N THEN avoid_side
      - IF d3 is not N AND d4 is N AND d2 is not N THEN -avoid_side
      - IF d3 is not N AND d2 is not N AND d4 is not N THEN straight
  - name: keep
    activation: [d1 is VN, d5 is VN]
    rules:
      - IF d1 is VN THEN keep
      - IF d5 is VN THEN -keep
