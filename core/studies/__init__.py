"""Experiment harnesses over the filter maths (``markovgps simulate``): the paper's comparison
and the self-calibration study."""
