"""The autopilots' own airspeed checks as methods: ``px4`` and ``ardupilot``, on the same flights as uavfdd.

Each baseline is a :class:`~.base.Check` (the autopilot's rule, with its state) inside the shared
coordinator :class:`~.base.BaselineEstimator` (gating, the autopilot's 10 Hz schedule, alerts and
payloads), built by its method's factory (:data:`uavfdd.estimator.methods.METHODS`):

- :mod:`.px4`: PX4 ``airspeed_selector`` — innovation integral, data-stuck, optional load-factor
  check and the persistence before the sensor is declared invalid, on PX4's wind estimator;
- :mod:`.ardupilot`: ArduPilot ``AP_Airspeed`` — the health probability on the test ratio of an
  EKF3-like wind/airspeed filter;
- :mod:`.airdata`: the wind-triangle math both filters share; :mod:`.settings`: their parameters.

Adding a method: write its rule as a class with ``rate_hz``, ``name``, ``start(t)`` and
``tick(t, inputs) -> Verdict | None``, its settings as a frozen dataclass nested in
:class:`~uavfdd.estimator.settings.EstimatorSettings`, and a factory in
:mod:`uavfdd.estimator.methods` (README, "Side by side with the autopilots"). This package is not
imported by the estimator's settings, only its :mod:`.settings` module, so it may use them.
"""
