"""savo: Sequential Adversarial Learning for Self-Supervised Deep Visual Odometry.

A PyTorch toolkit for self-supervised monocular depth and visual odometry
(Li, Xue, Wang, Yan, Zha, ICCV 2019): training, streaming inference and the
field's evaluation protocols.
"""

from savo.version import __version__ as __version__  # (the redundant alias marks a re-export)


def __getattr__(name: str):
    # Lazy so that `import savo` stays cheap (no torch import for the CLI's --help).
    if name == "Odometry":
        from savo.infer.engine.odometry import Odometry

        return Odometry
    raise AttributeError(f"module 'savo' has no attribute {name!r}")
