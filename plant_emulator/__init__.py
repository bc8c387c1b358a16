"""Plant emulator: the gimbal's true dynamics, its drives on the bus, and the HIL harness."""
