"""Live monitor: the pipeline behind ``uavfdd monitor``, ``uavfdd replay`` and ``uavfdd demo``.

- :mod:`~uavfdd.monitor.monitor`: :class:`~uavfdd.monitor.monitor.Monitor`, the pipeline, and its design;
- :mod:`~uavfdd.monitor.runner`: run it until the source ends or a signal stops it;
- :mod:`~uavfdd.monitor.intake`: the ingest side (source, ingest thread or child process);
- :mod:`~uavfdd.monitor.feed`: what the worker reads its items from, and the bounded queue;
- :mod:`~uavfdd.monitor.worker`: the worker thread that routes items to the estimators and the sinks;
- :mod:`~uavfdd.monitor.sinkset`: the run's sinks; :mod:`~uavfdd.monitor.threaded_sink`: a slow
  sink on its own thread;
- :mod:`~uavfdd.monitor.link`: link loss and telemetry gaps; :mod:`~uavfdd.monitor.status`: status
  payloads with the pipeline's counters;
- :mod:`~uavfdd.monitor.summary`: what a run did; :mod:`~uavfdd.monitor.warm_up`: loading the
  estimator's compiled kernels ahead of time;
- :mod:`~uavfdd.monitor.options`: the ``[monitor]`` settings (all of a run's: :mod:`uavfdd.settings`);
- :mod:`~uavfdd.monitor.demo`: ``uavfdd demo``.

The modules are imported from where they live (``from uavfdd.monitor.runner import run_replay``):
:mod:`uavfdd.settings` reads :mod:`~uavfdd.monitor.options`, and the monitor reads
:mod:`uavfdd.settings`, so this package imports nothing itself.
"""
