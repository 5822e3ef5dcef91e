"""The claims study (``python -m cosim claims``): each of the paper's claims tested on a
scenario that excites its mechanism, against the ablation or rival that removes it, over
noise seeds and tunings, with verdicts that can say no; and the study's power, which weakened
controllers it detects (:mod:`.study` for the order of work)."""
