"""The master's step loop in C: its source, its compile on first use, and
the ctypes layout that runs it."""
