"""Identification (layer 4): fitting unstated model parameters to measurements
(:mod:`.calibrate`, static isotonic heating curves)."""
