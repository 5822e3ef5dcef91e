"""FMPy-based co-simulation master for the IPBSMC Aero 2 FMUs (``python -m cosim``)."""

__version__ = "0.1.0"
