"""The per-frame engine (:class:`savo.infer.engine.odometry.Odometry`, also ``savo.Odometry``)
and its stages, one module each:

- :mod:`~savo.infer.engine.frame`: what a frame gives (:class:`FrameResult`), accepted images;
- :mod:`~savo.infer.engine.networks`: the paper's networks on one frame (resize, flow, step);
- :mod:`~savo.infer.engine.geometric_pose`: the pose from the essential matrix of a dense flow;
- :mod:`~savo.infer.engine.road_scale`: the step's length in metres from the road's plane;
- :mod:`~savo.infer.engine.history`: the trajectory, sources and timings kept of a stream;
- :mod:`~savo.infer.engine.precision`, :mod:`~savo.infer.engine.threads`: fp32 / bf16, the
  worker thread and the split of the cores.
"""
