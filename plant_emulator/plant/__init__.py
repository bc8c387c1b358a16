"""The emulated plant and its drives and IMU on the bus (imports only log_io below it)."""
