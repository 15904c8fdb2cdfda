# Seeded random nine-obstacle fields (the training and benchmark scenario).
scenario: random
