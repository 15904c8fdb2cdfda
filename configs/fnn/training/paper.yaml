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
loss: normalised           # the paper's undefined error E read as the MSE of TG / 80 (fnn_torch.training.LOSSES)
cost_weight: 0.0            # the candidate-cost term (fnn_torch.training.cost_at); 0 = off
