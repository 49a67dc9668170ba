"""Many closed-loop runs at once: sweeps over plant, loop and gain variables, gain tuning, on Dask.

``variables`` (what varies, checked), ``point`` (one run, what a worker executes), ``costs``,
``engine`` (the Dask cluster), ``table`` (journal, CSV/JSON), ``run`` (a whole sweep,
resumable), ``plots``, ``tune`` (gain search with scipy), ``bench`` (``delta bench sweep``).
ROS-free; the ``delta sweep`` / ``delta tune`` commands are thin wrappers.
"""
