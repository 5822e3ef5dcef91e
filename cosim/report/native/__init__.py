"""The metrics' C kernel (``sections.c``), compiled on first use like the step loop."""
