"""Identification of a muscle's parameters from measurements: ``identify`` (time series of
power, length and optionally temperature) and ``calibrate`` (a static heating curve), on one
fitting core (:mod:`.core`)."""
