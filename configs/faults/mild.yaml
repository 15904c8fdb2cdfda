# Occasional, short faults: what a healthy robot meets now and then. Probabilities are per control step and
# per target sensor (or group); durations in control steps; see ugv_gym/faults.py for each kind.
dropout: {probability: 0.01, duration_steps: 3}
stuck: {probability: 0.001, duration_steps: 20}
spike: {probability: 0.02, duration_steps: 1, sample_probability: 0.2}
drift: {probability: 0.0005, duration_steps: 50, rate_cm_per_step: 0.2}
group_loss: {probability: 0.0005, duration_steps: 5}
compass: {probability: 0.005, duration_steps: 10, offset_deg: 10.0}
