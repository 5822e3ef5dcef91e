"""The Aero2Plant FMU: its pythonfmu slave class (``aero2plant_slave``)."""
