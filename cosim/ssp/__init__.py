"""Interoperability: the loop as an SSP 1.0 package, or as a container FMU."""
