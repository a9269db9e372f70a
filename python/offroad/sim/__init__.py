"""The simulator: the world and its camera (the vehicle model is `offroad.vehicle`)."""
