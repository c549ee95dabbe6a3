"""The biped simulator: the MuJoCo model, explicit forces, MJX pipeline, metrics, devices."""
