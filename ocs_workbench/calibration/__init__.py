"""Static in-situ calibration of the strip model, in parts (the public entry point, and the
design notes, are :mod:`ocs_workbench.calibrate`, which re-exports the public names).

- :mod:`.holds`: the holds (:class:`~.holds.Holds`), the tare and the settled hold means;
- :mod:`.model`: the fitted parameters, the static flexibility (rigid + pinned-beam parts) and
  the fit's model with its Jacobian;
- :mod:`.result`: :class:`~.result.CalibrationResult`;
- :mod:`.fit`: :func:`~.fit.calibrate`, the least squares, the uncertainty and the warnings.
"""
