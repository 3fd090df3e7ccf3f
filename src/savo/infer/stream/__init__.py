"""The ``savo infer`` stream: a source in, files out, frame by frame.

- :mod:`~savo.infer.stream.run`: the run loop (:func:`infer_to_folder`);
- :mod:`~savo.infer.stream.options`, :mod:`~savo.infer.stream.intrinsics`: the flags and
  the camera intrinsics, checked before any work;
- :mod:`~savo.infer.stream.sources`, :mod:`~savo.infer.stream.frame_screen`: videos, image
  folders, cameras and URLs; blank and repeated frames;
- :mod:`~savo.infer.stream.records`, :mod:`~savo.infer.stream.run_files`: the per-frame
  records and files, stop signals, ``--resume``;
- :mod:`~savo.infer.stream.writers`, :mod:`~savo.infer.stream.summary`: depth maps,
  trajectories, plot and ``summary.json``;
- :mod:`~savo.infer.stream.ground_scale`: the ground-plane scale of a network-pose run.
"""
