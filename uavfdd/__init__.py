"""uavfdd: live air-data sensor fault detection and diagnosis for MAVLink aircraft."""

__version__ = "0.1.0"
