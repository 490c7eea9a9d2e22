"""Studies behind the presets: calibration of the plant (the study :mod:`.calibration`,
its command :mod:`.calibrate`), its sensitivity (:mod:`.sensitivity`), the robust
controller's design (:mod:`.design`), its thermocouple-check thresholds
(:mod:`.sensors`) and controllability and observability (:mod:`.observability`).
"""
