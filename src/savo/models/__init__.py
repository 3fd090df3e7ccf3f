"""The networks of Sec. 3 / 4.1 and the sequence model that ties them together."""

from savo.models.batch import ClipBatch, ClipItem
from savo.models.code_lstm import CodeLSTM, LSTMState
from savo.models.depth_net import DepthNet, disp_to_depth
from savo.models.discriminator import Discriminator
from savo.models.flow_encoder import FlowEncoder
from savo.models.layers import ConvEncoder, SkipDecoder
from savo.models.outputs import SequenceOutputs, StreamOutputs
from savo.models.pose_mask_net import PoseMaskNet
from savo.models.sequence_model import SequenceModel, StreamState, tc_pairs

__all__ = [
    "ClipBatch",
    "ClipItem",
    "SequenceOutputs",
    "StreamOutputs",
    "CodeLSTM",
    "LSTMState",
    "ConvEncoder",
    "SkipDecoder",
    "DepthNet",
    "disp_to_depth",
    "Discriminator",
    "FlowEncoder",
    "PoseMaskNet",
    "SequenceModel",
    "StreamState",
    "tc_pairs",
]
