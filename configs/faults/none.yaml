# No faults (the default): every fault kind is off.
{}
