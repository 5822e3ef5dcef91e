"""The Aero2HIL FMU: the plant interface backed by a real or emulated Aero 2."""
