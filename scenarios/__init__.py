"""Shipped bench scenarios as package data: installs as ``controller.scenarios``."""
