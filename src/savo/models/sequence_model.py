"""The whole generator of Sec. 3 over a clip, plus one-frame streaming for inference.

:class:`SequenceModel` builds exactly the components the config enables:

=============  =====================================================================
component      built when
=============  =====================================================================
flow_encoder   ``model.use_code`` (FlowEncoder C; DepthNet/PoseMaskNet take codes)
code_lstm      ``model.use_lstm`` (CodeLSTM U; otherwise the raw codes are used)
depth_net      always
pose_net       always (its mask decoder only with ``model.use_mask``; its code input
               only with ``use_code and pose_uses_code``)
discriminator  ``model.use_gan`` (a submodule so it moves and checkpoints with the
               model, but never run by :meth:`forward`; give it its own optimiser via
               :meth:`discriminator_parameters`, the rest via :meth:`generator_parameters`)
=============  =====================================================================

Frame conventions: for a clip of L frames, ``T[:, i] = T_{i}_{i+1}`` maps points of
frame i+1 into frame i (pose[i+1] = pose[i] @ T[:, i]), and view synthesis warps source
frame i into target frame i+1 with the target's depth.

Warping is done at full resolution for every scale (:func:`warp_frames`): the scale-s
disparity of the target is upsampled (bilinear) to the input size and inverted to depth, and
the full-resolution source image is warped with the full-resolution K (monodepth2's choice:
low-resolution warps compare blurred images and leave holes that the coarse scales learn to
exploit).

Trajectory consistency (``model.use_tc``): the clip's L-1 consecutive transforms are cut
into windows of ``loss.tc_window`` transforms (frames w .. w+tc_window for
w = 0, tc_window, 2 tc_window, ..., the last one clipped to the clip). Inside each window
every pair (i, i+span) for span in ``loss.tc_spans`` whose two frames both lie in the
window is used (overlapping pairs, as the paper's A->B->C->D example with T_A^C and
T_B^D). See :func:`tc_pairs`. For each pair the pose net predicts ``T_i_{i+span}``
directly and it is compared with the product ``T_i_{i+1} @ ... @ T_{i+span-1}_{i+span}``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from savo.config import Config, ModelConfig
from savo.errors import ConfigError
from savo.geometry import compose, inverse_warp, mat_to_pose_vec, pose_vec_to_mat
from savo.models.code_lstm import CodeLSTM, LSTMState
from savo.models.depth_net import DepthNet
from savo.models.discriminator import Discriminator
from savo.models.flow_encoder import FlowEncoder
from savo.models.layers import check_encoder_channels
from savo.models.outputs import SequenceOutputs, StreamOutputs
from savo.models.pose_mask_net import PoseMaskNet
from savo.utils.shapes import check_shape

__all__ = ["SequenceModel", "StreamState", "tc_pairs", "chain_poses", "warp_frames"]


def tc_pairs(seq_len: int, spans: list[int] | tuple[int, ...], window: int) -> dict[int, list[tuple[int, int]]]:
    """Frame pairs (i, i+span) of the trajectory-consistency loss for a clip of ``seq_len`` frames.

    Windows of ``window`` transforms start at frames 0, window, 2*window, ...; the last one
    is clipped to the clip. Within a window, every (i, i+span) with both frames inside is
    used. Spans with no pair are left out of the result.

    >>> tc_pairs(9, [2, 4, 8], 8)[4]
    [(0, 4), (1, 5), (2, 6), (3, 7), (4, 8)]
    """
    if window < 1:
        raise ConfigError(f"loss.tc_window must be at least 1, got {window}")
    pairs: dict[int, list[tuple[int, int]]] = {}
    for span in spans:
        if span < 2:
            raise ConfigError(f"loss.tc_spans must be at least 2 (span 1 is the consecutive pose), got {span}")
        found = []
        for start in range(0, max(seq_len - 1, 0), window):
            end = min(start + window, seq_len - 1)
            found.extend((i, i + span) for i in range(start, end - span + 1))
        if found:
            pairs[span] = found
    return pairs


@dataclass
class StreamState:
    """What :meth:`SequenceModel.step` carries from one frame to the next.

    Attributes:
        lstm: CodeLSTM state (h, c) or None (no LSTM).
        image: (B, 3, H, W) previous image.
        depth: (B, 1, H, W) previous full-resolution depth.
        code: (B, D) previous refined code, or None (no codes).
    """

    lstm: LSTMState | None
    image: torch.Tensor
    depth: torch.Tensor
    code: torch.Tensor | None


def chain_poses(T: torch.Tensor, src: list[int], tgt: list[int]) -> torch.Tensor:
    """``T_i_j = T_i_{i+1} @ ... @ T_{j-1}_j`` for each pair: T (B, L-1, 4, 4) -> (B, n, 4, 4)."""
    out: list[torch.Tensor | None] = [None] * len(src)
    by_span: dict[int, list[int]] = {}
    for k, (i, j) in enumerate(zip(src, tgt)):
        by_span.setdefault(j - i, []).append(k)
    for span, ks in by_span.items():  # one batched product per span length
        starts = [src[k] for k in ks]
        product = T[:, starts]
        for m in range(1, span):
            product = compose(product, T[:, [i + m for i in starts]])
        for n, k in enumerate(ks):
            out[k] = product[:, n]
    return torch.stack(out, 1)  # type: ignore[arg-type]


def _fold(x: torch.Tensor) -> torch.Tensor:
    """(B, N, ...) -> (B*N, ...)."""
    return x.reshape((x.shape[0] * x.shape[1],) + tuple(x.shape[2:]))


def _unfold(x: torch.Tensor, b: int) -> torch.Tensor:
    """(B*N, ...) -> (B, N, ...)."""
    return x.reshape((b, x.shape[0] // b) + tuple(x.shape[1:]))


def _pair_intrinsics(K: torch.Tensor, n_pairs: int) -> torch.Tensor:
    """(B, 3, 3) -> (B*n_pairs, 3, 3) float32, each clip's K for each of its pairs (the _fold order)."""
    b = K.shape[0]
    return K[:, None].expand(b, n_pairs, 3, 3).reshape(b * n_pairs, 3, 3).float()


def warp_frames(
    images: torch.Tensor, disps: list[torch.Tensor], T: torch.Tensor, K: torch.Tensor, src_idx: list[int], tgt_idx: list[int]
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Frames ``src_idx`` of ``images`` (B, L, 3, H, W) warped into frames ``tgt_idx`` with the
    targets' disparities ``disps`` (a list over scales of (B, L, 1, h_s, w_s), each upsampled
    to H x W) and ``T`` (B, n, 4, 4) ``T_src_tgt``; K (B, 3, 3) at H x W. Every scale in one
    call. Returns (warped, valid): lists over the scales of (B, n, 3, H, W) and (B, n, 1, H, W)."""
    b, _, _, h, w = images.shape
    n_pairs = len(src_idx)
    n = b * n_pairs
    target_depths = []
    for disp in disps:
        d = _fold(disp[:, tgt_idx])
        if tuple(d.shape[-2:]) != (h, w):
            d = F.interpolate(d, size=(h, w), mode="bilinear", align_corners=False)
        target_depths.append(1.0 / d.float())
    s = len(disps)
    src = _fold(images[:, src_idx]).repeat(s, 1, 1, 1)
    warped, valid = inverse_warp(
        src,
        torch.cat(target_depths, 0),
        _fold(T).repeat(s, 1, 1),
        _pair_intrinsics(K, n_pairs).repeat(s, 1, 1),
    )
    return [_unfold(x, b) for x in warped.split(n, 0)], [_unfold(x, b) for x in valid.split(n, 0)]


class SequenceModel(nn.Module):
    """Flow encoder + CodeLSTM + DepthNet + PoseMaskNet (+ Discriminator) of Sec. 3.

    Args:
        model_cfg: ``cfg.model``.
        tc_spans, tc_window: ``cfg.loss.tc_spans`` and ``cfg.loss.tc_window``.
    """

    def __init__(self, model_cfg: ModelConfig, tc_spans: list[int] | tuple[int, ...] = (2, 4, 8), tc_window: int = 8):
        super().__init__()
        m = model_cfg
        if m.use_lstm and not m.use_code:
            raise ConfigError("model.use_lstm=true needs model.use_code=true (the LSTM refines the flow codes)")
        channels = check_encoder_channels(m.encoder_channels)
        if not 1 <= m.num_scales <= 5:
            raise ConfigError(f"model.num_scales must be in 1..5, got {m.num_scales}")
        self.cfg = m
        self.use_code = m.use_code
        self.use_tc = m.use_tc
        self.num_scales = m.num_scales
        self.tc_spans = list(tc_spans)
        self.tc_window = tc_window
        if m.use_tc:
            tc_pairs(max(self.tc_spans) + 1, self.tc_spans, tc_window)  # validates spans/window early
        code_dim = m.code_dim if m.use_code else None
        self.pose_uses_flow = m.pose_uses_flow
        self.flow_encoder = FlowEncoder(channels, m.code_dim, norm=m.flow_norm) if m.use_code else None
        self.code_lstm = CodeLSTM(m.code_dim, m.lstm_hidden, m.lstm_layers) if m.use_lstm else None
        self.depth_net = DepthNet(
            channels,
            code_dim,
            m.num_scales,
            m.min_depth,
            m.max_depth,
            norm=m.depth_norm,
            init_depth=m.depth_init,
        )
        self.pose_net = PoseMaskNet(
            channels,
            code_dim if m.pose_uses_code else None,
            use_mask=m.use_mask,
            num_scales=m.num_scales,
            pose_scale=m.pose_scale,
            rotation_gain=m.pose_rotation_gain,
            norm=m.pose_norm,
            use_flow=m.pose_uses_flow,
        )
        self.discriminator = Discriminator(channels) if m.use_gan else None

    @property
    def needs_flow(self) -> bool:
        """Whether the model reads optical flow (:attr:`savo.config.ModelConfig.reads_flow`)."""
        return self.cfg.reads_flow

    @classmethod
    def from_config(cls, cfg: Config) -> "SequenceModel":
        return cls(cfg.model, cfg.loss.tc_spans, cfg.loss.tc_window)

    # ------------------------------------------------------------------ parameters
    def components(self) -> dict[str, nn.Module]:
        """The networks this model has, by attribute name (switched-off ones are absent)."""
        names = ("flow_encoder", "code_lstm", "depth_net", "pose_net", "discriminator")
        return {n: getattr(self, n) for n in names if getattr(self, n) is not None}

    def generator_parameters(self) -> list[nn.Parameter]:
        """Every parameter except the discriminator's (the Adam group of Sec. 4.1)."""
        disc = set() if self.discriminator is None else {id(p) for p in self.discriminator.parameters()}
        return [p for p in self.parameters() if id(p) not in disc]

    def discriminator_parameters(self) -> list[nn.Parameter]:
        return [] if self.discriminator is None else list(self.discriminator.parameters())

    # ------------------------------------------------------------------ clip forward
    def _check_inputs(self, images: torch.Tensor, flows: torch.Tensor | None, K: torch.Tensor | None) -> None:
        dims = check_shape("images", images, ("B", "L", 3, "H", "W"), "SequenceModel")
        if dims["L"] < 2:
            raise ValueError(f"SequenceModel: a clip needs at least 2 frames, got L={dims['L']}")
        if self.needs_flow:
            if flows is None:
                raise ValueError("SequenceModel: this model uses optical flow; pass flows (B, L, 2, H, W)")
            check_shape("flows", flows, ("B", "L", 2, "H", "W"), "SequenceModel", dims)
        if K is not None:
            check_shape("K", K, ("B", 3, 3), "SequenceModel", dims)

    def forward(self, images: torch.Tensor, flows: torch.Tensor | None, K: torch.Tensor | None = None) -> SequenceOutputs:
        """Run the generator over clips.

        Args:
            images: (B, L, 3, H, W) in [0, 1].
            flows: (B, L, 2, H, W) normalised flows (flows[:, t] = F(I_{t-1}, I_t)); may be
                None when the model reads no flow.
            K: (B, 3, 3) intrinsics at the input resolution; None: no view synthesis (depth
                and pose only, ``warped`` and ``valid`` are None).
        Returns the :class:`savo.models.outputs.SequenceOutputs` of the clips: depth at every
        scale, the consecutive poses, the masks, the trajectory-consistency poses (with
        ``model.use_tc``) and every scale's warp of frame i into frame i+1.
        """
        self._check_inputs(images, flows, K)
        b, n_frames = images.shape[:2]

        codes = refined = None
        if self.use_code:
            codes = _unfold(self.flow_encoder(_fold(flows)), b)
            refined = self.code_lstm(codes)[0] if self.code_lstm is not None else codes

        disps, depths = self.depth_net(_fold(images), None if refined is None else _fold(refined))
        disp = [_unfold(d, b) for d in disps]
        depth = [_unfold(d, b) for d in depths]

        # Pose pairs: the L-1 consecutive ones first (they get masks), then the TC pairs.
        src_idx = list(range(n_frames - 1))
        tgt_idx = list(range(1, n_frames))
        pairs = tc_pairs(n_frames, self.tc_spans, self.tc_window) if self.use_tc else {}
        for span_pairs in pairs.values():
            src_idx += [i for i, _ in span_pairs]
            tgt_idx += [j for _, j in span_pairs]
        pose_vec, masks = self._pair_poses(images, flows, depth[0], refined, src_idx, tgt_idx)
        consecutive = pose_vec[:, : n_frames - 1]
        T = pose_vec_to_mat(consecutive)
        out = SequenceOutputs(disp=disp, depth=depth, pose_vec=consecutive, T=T, codes=codes, refined_codes=refined)
        if masks is not None:
            out.mask = [m.reshape((n_frames - 1, b) + tuple(m.shape[1:])).transpose(0, 1) for m in masks]

        offset = n_frames - 1
        for span, span_pairs in pairs.items():
            n = len(span_pairs)
            out.tc_pairs[span] = span_pairs
            out.tc_direct[span] = pose_vec[:, offset : offset + n]
            offset += n
            out.tc_composed[span] = mat_to_pose_vec(chain_poses(T, [i for i, _ in span_pairs], [j for _, j in span_pairs]))

        if K is not None:
            out.warped, out.valid = warp_frames(images, disp, T, K, src_idx[: n_frames - 1], tgt_idx[: n_frames - 1])
        return out

    def _pair_poses(
        self,
        images: torch.Tensor,
        flows: torch.Tensor | None,
        depth0: torch.Tensor,
        refined: torch.Tensor | None,
        src_idx: list[int],
        tgt_idx: list[int],
    ) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        """PoseMaskNet over every pair in one batch: (pose vectors (B, n_pairs, 6) float32,
        masks of the first L-1 (consecutive) pairs, pair-major, or None)."""
        b, n_frames = images.shape[:2]
        n_pairs = len(src_idx)
        pose_codes = self.pose_net.code_dim is not None

        def gather(x: torch.Tensor, idx: list[int]) -> torch.Tensor:
            # (B, L, ...) -> (n_pairs*B, ...) pair-major, so the consecutive pairs come first.
            return x[:, idx].transpose(0, 1).reshape((len(idx) * b,) + tuple(x.shape[2:]))

        pose_vec, masks = self.pose_net(
            gather(images, src_idx),
            gather(depth0, src_idx),
            gather(images, tgt_idx),
            gather(depth0, tgt_idx),
            gather(refined, src_idx) if pose_codes else None,
            gather(refined, tgt_idx) if pose_codes else None,
            with_mask=True,
            mask_items=(n_frames - 1) * b,
            flow=self._pair_flows(flows, src_idx, tgt_idx) if self.pose_uses_flow else None,
        )
        # Geometry in float32 whatever the autocast dtype.
        return pose_vec.float().reshape(n_pairs, b, 6).transpose(0, 1), masks

    @staticmethod
    def _pair_flows(flows: torch.Tensor, src_idx: list[int], tgt_idx: list[int]) -> torch.Tensor:
        """F(I_i, I_j) of every pose pair, pair-major (n_pairs*B, 2, H, W): consecutive flows
        as given, longer spans chained from them (:func:`savo.geometry.chain_flows`)."""
        from savo.geometry import chain_flows

        chained: dict[tuple[int, int], torch.Tensor] = {}

        def flow_between(i: int, j: int) -> torch.Tensor:
            # F(i, j) = F(i, j-1) chained with F(j-1, j); spans share their shorter prefixes.
            if j == i + 1:
                return flows[:, j]
            if (i, j) not in chained:
                chained[(i, j)] = chain_flows(flow_between(i, j - 1), flows[:, j])
            return chained[(i, j)]

        with torch.no_grad():  # flows are inputs: no gradient flows into them
            flows = flows.float()
            return torch.cat([flow_between(i, j) for i, j in zip(src_idx, tgt_idx)], 0)

    # ------------------------------------------------------------------ streaming
    def encode_frame(
        self,
        image: torch.Tensor,
        flow: torch.Tensor | None = None,
        lstm_state: LSTMState | None = None,
        image_features: list[torch.Tensor] | None = None,
    ) -> tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor | None, LSTMState | None]:
        """One new frame -> (disps, depths (lists over scales of (B, 1, h_s, w_s)), refined code
        (B, D) or None, new LSTM state).

        ``flow`` (B, 2, H, W) is F(I_prev, I_new) normalised by (W, H); None means zeros
        (the first frame of a stream). Ignored when the model reads no flow. ``image_features``:
        ``depth_net.encode(image)`` if already computed (the online engine runs it while
        the flow is computed).
        """
        dims = check_shape("image", image, ("B", 3, "H", "W"), "SequenceModel.encode_frame")
        refined = None
        if self.needs_flow:
            if flow is None:
                flow = image.new_zeros((image.shape[0], 2) + tuple(image.shape[-2:]))
            else:
                check_shape("flow", flow, ("B", 2, "H", "W"), "SequenceModel.encode_frame", dims)
        if self.use_code:
            refined = self.flow_encoder(flow)
            if self.code_lstm is not None:
                refined, lstm_state = self.code_lstm.step(refined, lstm_state)
        disps, depths = self.depth_net(image, refined, features=image_features)
        return disps, depths, refined, lstm_state

    def relative_pose(
        self,
        img_a: torch.Tensor,
        depth_a: torch.Tensor,
        img_b: torch.Tensor,
        depth_b: torch.Tensor,
        code_a: torch.Tensor | None = None,
        code_b: torch.Tensor | None = None,
        flow: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Pose of ``T_a_b`` (points of frame b -> frame a) without the mask: (pose_vec (B, 6), T (B, 4, 4)).

        ``flow`` (B, 2, H, W): normalised F(I_a, I_b), used when the pose net reads flow
        (None there means zeros)."""
        use = self.pose_net.code_dim is not None
        if self.pose_uses_flow and flow is None:
            flow = img_a.new_zeros((img_a.shape[0], 2) + tuple(img_a.shape[-2:]))
        pose_vec, _ = self.pose_net(
            img_a,
            depth_a,
            img_b,
            depth_b,
            code_a if use else None,
            code_b if use else None,
            with_mask=False,
            flow=flow if self.pose_uses_flow else None,
        )
        pose_vec = pose_vec.float()
        return pose_vec, pose_vec_to_mat(pose_vec)

    def step(
        self,
        image: torch.Tensor,
        flow: torch.Tensor | None = None,
        state: StreamState | None = None,
        image_features: list[torch.Tensor] | None = None,
    ) -> tuple[StreamOutputs, StreamState]:
        """Process ONE new frame online (no discriminator, no mask decoder).

        Args:
            image: (B, 3, H, W) new frame in [0, 1].
            flow: (B, 2, H, W) normalised flow F(I_prev, I_new), or None (zeros).
            state: what the previous call returned; None at the start of a stream.
        Returns:
            ``{"disp": (B,1,H,W), "depth": (B,1,H,W), "refined_code": (B,D) or None,
            "pose_vec": (B,6) or None, "T": (B,4,4) or None}`` where T = T_{prev}_{new}
            (None for the first frame), and the new :class:`StreamState`.
        In eval mode the outputs equal those of :meth:`forward` on the same clip.
        """
        disps, depths, refined, lstm_state = self.encode_frame(
            image, flow, None if state is None else state.lstm, image_features=image_features
        )
        pose_vec = T = None
        if state is not None:
            pose_vec, T = self.relative_pose(state.image, state.depth, image, depths[0], state.code, refined, flow)
        new_state = StreamState(lstm=lstm_state, image=image, depth=depths[0], code=refined)
        return {"disp": disps[0], "depth": depths[0], "refined_code": refined, "pose_vec": pose_vec, "T": T}, new_state
