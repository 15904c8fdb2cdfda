# fit(preset="adam"), the default: full-batch Adam with a validation split, early stopping and the best
# validation parameters restored. These are also TrainingConfig's defaults (tests/fnn_torch/test_training.py).
optimizer: adam
learning_rate: 0.05        # parameters are cm and deg: a step of about 0.05 cm / deg
epochs: 3000
batch_size: null           # full batch
validation_fraction: 0.2
patience: 200              # epochs without a better validation loss
target_loss: null
anchor_weight: 0.0
loss: normalised           # the paper's undefined error E read as the MSE of TG / 80 (fnn_torch.training.LOSSES)
cost_weight: 0.0            # the candidate-cost term (fnn_torch.training.cost_at); 0 = off
