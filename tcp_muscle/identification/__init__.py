"""Identification (layer 4): fitting unstated model parameters to measurements, on one fitting
core (:mod:`.core`): :mod:`.calibrate` (static isotonic heating curves) and :mod:`.identify`
(time series of power, length and optionally temperature)."""
