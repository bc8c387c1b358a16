"""Example deployment configurations as package data: installs as ``controller.configs``."""
