"""
Plots (matplotlib, headless Agg) of the platform's motion.

- :mod:`.recording`: the paper-style figures from a rosbag2/MCAP recording
  (:func:`~.recording.plot_recording`, used by ``vibrobot plot`` and
  ``vibrobot demo``).
"""
