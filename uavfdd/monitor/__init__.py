"""Live monitor: the pipeline behind ``uavfdd monitor``, ``uavfdd replay`` and ``uavfdd demo``.

- :mod:`~uavfdd.monitor.monitor`: :class:`~uavfdd.monitor.monitor.Monitor`, the pipeline (its design);
- :mod:`~uavfdd.monitor.runner`: run it until the source ends or a signal stops it;
- :mod:`~uavfdd.monitor.options`: the ``[monitor]`` settings (the rest: :mod:`uavfdd.settings`);
- :mod:`~uavfdd.monitor.feed`: what the worker reads its items from, and the bounded queue;
- :mod:`~uavfdd.monitor.threaded_sink`: a slow sink on its own thread;
- :mod:`~uavfdd.monitor.summary`: what a run did;
- :mod:`~uavfdd.monitor.warm_up`: loading the estimator's compiled kernels ahead of time;
- :mod:`~uavfdd.monitor.demo`: ``uavfdd demo``.
"""
