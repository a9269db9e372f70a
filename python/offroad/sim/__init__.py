"""The simulator: world, camera and vehicle."""
