"""Training: the ``savo train`` run, its checkpoints, and loading trained models.

- :func:`savo.train.trainer.train` / :class:`~savo.train.trainer.TrainOptions`: a run.
- :func:`savo.train.checkpoint.load_model`: ``(SequenceModel, Config)`` of a checkpoint,
  for inference; :func:`~savo.train.checkpoint.load_checkpoint` for the raw dict (both
  live in :mod:`savo.checkpoint_io`, below ``train`` and ``infer``, and are re-exported).

One module per concern: ``checkpoint`` (format, rotation, loading), ``optim`` (optimisers,
LR schedule), ``sampler`` (deterministic resumable data order), ``loader`` (DataLoaders),
``step`` (one GAN iteration), ``validate``, ``logging`` (metrics.jsonl, TensorBoard,
progress), ``rng`` (seeding, RNG state), ``distributed`` (torchrun / DDP).
"""

from savo.train.checkpoint import FORMAT, load_checkpoint, load_model, save_checkpoint

__all__ = ["FORMAT", "load_checkpoint", "load_model", "save_checkpoint", "train", "TrainOptions"]


def __getattr__(name: str):
    # The trainer pulls in the data and loss modules; load it only when asked for.
    if name in ("train", "TrainOptions", "TrainResult"):
        from savo.train import trainer

        return getattr(trainer, name)
    raise AttributeError(f"module 'savo.train' has no attribute {name!r}")
