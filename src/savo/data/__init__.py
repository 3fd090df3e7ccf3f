"""Datasets of clips for training and evaluation, their augmentation and optical flow.

``build_dataset(cfg, split, with_flow)`` gives the dataset a config names; every dataset
is a :class:`SequenceDataset` whose items follow the batch contract (see
:mod:`savo.data.base`). ``check_dataset(cfg)`` walks a dataset and reports what is
missing or unreadable; ``prepare_flow_cache(cfg)`` fills the flow cache.
"""

from savo.data.base import SPLITS, SequenceDataset
from savo.data.check import DataReport, check_dataset
from savo.data.factory import DATASET_KINDS, build_dataset
from savo.data.flow import (
    DIS,
    FARNEBACK,
    DISParams,
    FarnebackParams,
    dense_flow,
    farneback_flow,
    flow_params_for,
    normalise_flow,
)
from savo.data.flow_cache import FlowCache
from savo.data.prepare import prepare_flow_cache
from savo.models.batch import ClipBatch, ClipItem

__all__ = [
    "ClipBatch",
    "ClipItem",
    "SPLITS",
    "SequenceDataset",
    "DataReport",
    "check_dataset",
    "DATASET_KINDS",
    "build_dataset",
    "FARNEBACK",
    "FarnebackParams",
    "DIS",
    "DISParams",
    "dense_flow",
    "farneback_flow",
    "flow_params_for",
    "normalise_flow",
    "FlowCache",
    "prepare_flow_cache",
]
