"""Analysis and plots, one concept per module (no ROS needed).

``recording`` (an MCAP recording -> arrays), ``motion`` (series analysis -> ``Summary``),
``classify`` (``MotionClass``, the ``P-l-m-n`` classes), ``report`` (the text report),
``export`` (CSV), ``figures`` (the one figure helper) with ``bag_plots`` / ``plots`` /
``sec33_plots``, and ``sweep`` (the Sec. 3.3 continuation and sweeps).
"""
