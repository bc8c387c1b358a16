"""The wire format as package data: installs as ``controller.wire`` (see pyproject.toml)."""
