# Continue tuning fnn-design (models/fnn_design) with a longer closed-loop search on larger field sets:
# train-fnn --config configs/train_fnn_continue.yaml
preset: anchored
initial_model: models/fnn_design/model.pt
seed: 1
env: {}
train_fields: 60
dagger_rounds: 0
validation_fields: 200
test_fields: 50
search_generations: 12
search_population: 16
search_fields: 60
search_sigma: 0.08
progress: false
