"""The controller comparison: every controller on identical runs; the tuned gains
ship in ``gains/``."""
