# Every infrared sensor gives no reading for the whole episode: the ultrasonic sensors carry the groups.
dropout: {start_step: 0, sensors: infrared}
