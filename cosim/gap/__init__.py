"""The gap budget (``python -m cosim gap``): which of the plant's non-idealities, within
their plausible ranges, explain the paper's hardware figures, alone and together."""
