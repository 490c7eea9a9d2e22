"""Studies behind the presets: calibration of the plant (:mod:`.calibrate`), its
sensitivity (:mod:`.sensitivity`) and the robust controller's design (:mod:`.design`).
"""
