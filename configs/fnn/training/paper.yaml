# fit(preset="paper"), section 3.3.2 read literally: plain full-batch gradient descent (Eqs. 14-16),
# learning rate 0.001, stop at a training loss of 0.001 or after 3000 epochs; no validation split.
optimizer: sgd
learning_rate: 0.001
epochs: 3000
batch_size: null
validation_fraction: 0.0
patience: null
target_loss: 0.001
anchor_weight: 0.0
cost_weight: 0.0
