# Frequent and longer faults of every kind: a stress test for the fusion and the controllers.
dropout: {probability: 0.05, duration_steps: 5}
stuck: {probability: 0.005, duration_steps: 40}
spike: {probability: 0.1, duration_steps: 2, sample_probability: 0.4}
drift: {probability: 0.002, duration_steps: 100, rate_cm_per_step: 0.5}
group_loss: {probability: 0.002, duration_steps: 10}
compass: {probability: 0.02, duration_steps: 20, offset_deg: 30.0}
