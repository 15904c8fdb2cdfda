# Every ultrasonic sensor gives no reading for the whole episode: the infrared sensors (10-80 cm) carry the groups.
dropout: {start_step: 0, sensors: ultrasonic}
