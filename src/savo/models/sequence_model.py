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

Warping is done at full resolution for every scale: the scale-s disparity of the target
is upsampled (bilinear) to the input size and inverted to depth, and the full-resolution
source image is warped with the full-resolution K (monodepth2's choice: low-resolution
warps compare blurred images and leave holes that the coarse scales learn to exploit).
With ``warp_resolution="native"`` (``loss.warp_resolution``) each scale warps the source
image area-downsampled to that scale's size with K resized to it (SfMLearner's form): the
coarse comparisons see blurred images, whose photometric error still slopes towards the
right depth when a near pixel moves further than a full-resolution window reaches.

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

from savo.config import Config, ModelConfig, SpanPose
from savo.errors import ConfigError
from savo.geometry import (
    compose,
    inverse_warp,
    invert_pose,
    mat_to_pose_vec,
    pose_vec_to_mat,
    resize_intrinsics,
    warp_depth,
)
from savo.models.code_lstm import CodeLSTM, LSTMState
from savo.models.depth_net import DepthNet
from savo.models.discriminator import Discriminator
from savo.models.flow_encoder import FlowEncoder
from savo.models.layers import check_encoder_channels
from savo.models.outputs import SequenceOutputs, StreamOutputs
from savo.models.pose_mask_net import PoseMaskNet
from savo.utils.shapes import check_shape

__all__ = ["SequenceModel", "StreamState", "tc_pairs"]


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


def _chain(T: torch.Tensor, src: list[int], tgt: list[int]) -> torch.Tensor:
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
            use_flow=m.depth_uses_flow,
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
            init_forward=m.pose_init_forward,
        )
        self.discriminator = Discriminator(channels) if m.use_gan else None

    @property
    def needs_flow(self) -> bool:
        """Whether the model reads optical flow (:attr:`savo.config.ModelConfig.reads_flow`)."""
        return self.cfg.reads_flow

    @property
    def depth_uses_flow(self) -> bool:
        """Whether DepthNet reads the frame's flow (``model.depth_uses_flow``)."""
        return self.depth_net.use_flow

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
    def _check_inputs(self, images: torch.Tensor, flows: torch.Tensor | None, K: torch.Tensor | None, with_warp: bool) -> None:
        dims = check_shape("images", images, ("B", "L", 3, "H", "W"), "SequenceModel")
        if dims["L"] < 2:
            raise ValueError(f"SequenceModel: a clip needs at least 2 frames, got L={dims['L']}")
        if self.needs_flow:
            if flows is None:
                raise ValueError("SequenceModel: this model uses optical flow; pass flows (B, L, 2, H, W)")
            check_shape("flows", flows, ("B", "L", 2, "H", "W"), "SequenceModel", dims)
        if with_warp:
            check_shape("K", K, ("B", 3, 3), "SequenceModel", dims)

    def forward(
        self,
        images: torch.Tensor,
        flows: torch.Tensor | None,
        K: torch.Tensor | None,
        *,
        with_tc: bool = True,
        with_warp: bool = True,
        span_warp: SpanPose | None = None,
        back_warp: bool = False,
        successor_warp: bool = False,
        depth_consistency: bool = False,
        warp_resolution: str = "full",
    ) -> SequenceOutputs:
        """Run the generator over clips.

        Args:
            images: (B, L, 3, H, W) in [0, 1].
            flows: (B, L, 2, H, W) normalised flows (flows[:, t] = F(I_{t-1}, I_t)); may be
                None when the model has no codes.
            K: (B, 3, 3) intrinsics at the input resolution (may be None with with_warp=False).
            with_tc: compute the long-span poses (only if the model uses TC).
            with_warp: compute the warped images (off for depth-only validation).
            span_warp: also warp frame i into frame i+span for the long-span pairs
                (:func:`tc_pairs` of ``tc_spans``; ``loss.lambda_ap_span``), with the
                ``composed`` consecutive poses, the ``direct`` long-span ones (needs TC) or
                ``both``; None: no long-span warps. Needs ``with_warp``.
            back_warp: also warp frame i+1 into frame i with ``T_i_{i+1}^-1``
                (``loss.lambda_ap_back``), finest scale. Needs ``with_warp``.
            successor_warp: also warp frame t+1 into frame t for the targets t = 1..L-2 at
                every scale, as ``warped`` is (``loss.min_reproj``'s second source). Needs
                ``with_warp``.
            depth_consistency: also move frame i+1's depth into frame i's camera and read
                frame i's depth there (``loss.lambda_gc``), finest scale. Needs ``with_warp``.
            warp_resolution: ``full`` (every scale's depth upsampled, full-resolution warps)
                or ``native`` (each scale warped at its own size; module docstring).
        Returns a :class:`savo.models.outputs.SequenceOutputs` dict (missing keys belong to
        switched-off components), s = 0..num_scales-1:
            ``codes``, ``refined_codes``: (B, L, D) (with codes);
            ``disp``, ``depth``: lists over s of (B, L, 1, H/2^s, W/2^s);
            ``pose_vec``: (B, L-1, 6) and ``T``: (B, L-1, 4, 4), T[:, i] = T_{i}_{i+1};
            ``mask``: list over s of (B, L-1, 1, H/2^s, W/2^s) for target frames 1..L-1;
            ``warped``: list over s of (B, L-1, 3, H, W): frame i warped into frame i+1
            with the scale-s depth upsampled to full resolution (``native``: (B, L-1, 3,
            H/2^s, W/2^s), at the scale's size); ``valid``: same, 1 channel;
            ``tc_pairs``: {span: [(i, i+span), ...]}, ``tc_direct`` and ``tc_composed``:
            {span: (B, n_span, 6)} direct and composed pose vectors of ``T_i_{i+span}``;
            with ``span_warp``: ``span_pairs`` [(i, j), ...] and ``span_warped``,
            ``span_valid``: one-item lists (scale 0 only) of (B, n_pairs, 3 or 1, H, W),
            frame i warped into frame j with ``T_i_j`` (``both``: the composed pairs, then
            the same pairs again with the direct poses);
            with ``back_warp``: ``back_warped``, ``back_valid``: one-item lists (scale 0) of
            (B, L-1, 3 or 1, H, W), frame i+1 warped into frame i;
            with ``successor_warp``: ``succ_warped``, ``succ_valid``: lists over s of
            (B, L-2, 3 or 1, ...) shaped as ``warped``, frame t+1 warped into frame t, t = 1..L-2;
            with ``depth_consistency``: ``gc_computed``, ``gc_sampled``, ``gc_valid``
            (B, L-1, 1, H, W) of :func:`savo.geometry.warp_depth` for each consecutive pair
            (target i+1, source i).
        """
        self._check_inputs(images, flows, K, with_warp)
        b, n_frames, _, h, w = images.shape
        out: SequenceOutputs = {}  # type: ignore[typeddict-item]  # disp, depth, pose_vec, T are set below

        refined = None
        if self.use_code:
            codes = _unfold(self.flow_encoder(_fold(flows)), b)
            refined = self.code_lstm(codes)[0] if self.code_lstm is not None else codes
            out["codes"], out["refined_codes"] = codes, refined

        disps, depths = self.depth_net(
            _fold(images), None if refined is None else _fold(refined), flow=_fold(flows) if self.depth_uses_flow else None
        )
        out["disp"] = [_unfold(d, b) for d in disps]
        out["depth"] = [_unfold(d, b) for d in depths]
        depth0 = out["depth"][0]

        # Pose pairs: the L-1 consecutive ones first (they get masks), then the TC pairs.
        src_idx = list(range(n_frames - 1))
        tgt_idx = list(range(1, n_frames))
        pairs = tc_pairs(n_frames, self.tc_spans, self.tc_window) if (self.use_tc and with_tc) else {}
        for span_pairs in pairs.values():
            src_idx += [i for i, _ in span_pairs]
            tgt_idx += [j for _, j in span_pairs]
        n_pairs = len(src_idx)
        pose_codes = self.pose_net.code_dim is not None

        def gather(x: torch.Tensor, idx: list[int]) -> torch.Tensor:
            # (B, L, ...) -> (n_pairs*B, ...) pair-major, so the consecutive pairs come first.
            return x[:, idx].transpose(0, 1).reshape((len(idx) * b,) + tuple(x.shape[2:]))

        pair_flows = None
        if self.pose_uses_flow:
            pair_flows = self._pair_flows(flows, src_idx, tgt_idx)
        pose_vec, masks = self.pose_net(
            gather(images, src_idx),
            gather(depth0, src_idx),
            gather(images, tgt_idx),
            gather(depth0, tgt_idx),
            gather(refined, src_idx) if pose_codes else None,
            gather(refined, tgt_idx) if pose_codes else None,
            with_mask=True,
            mask_items=(n_frames - 1) * b,
            flow=pair_flows,
        )
        # Geometry in float32 whatever the autocast dtype.
        pose_vec = pose_vec.float().reshape(n_pairs, b, 6).transpose(0, 1)  # (B, n_pairs, 6)
        consecutive = pose_vec[:, : n_frames - 1]
        T = pose_vec_to_mat(consecutive)
        out["pose_vec"], out["T"] = consecutive, T
        if masks is not None:
            out["mask"] = [m.reshape((n_frames - 1, b) + tuple(m.shape[1:])).transpose(0, 1) for m in masks]

        if pairs:
            out["tc_pairs"], out["tc_direct"], out["tc_composed"] = pairs, {}, {}
            offset = n_frames - 1
            for span, span_pairs in pairs.items():
                n = len(span_pairs)
                out["tc_direct"][span] = pose_vec[:, offset : offset + n]
                offset += n
                out["tc_composed"][span] = mat_to_pose_vec(_chain(T, [i for i, _ in span_pairs], [j for _, j in span_pairs]))

        if with_warp:
            if warp_resolution not in ("full", "native"):
                raise ValueError(f"warp_resolution must be 'full' or 'native', got {warp_resolution!r}")
            out["warped"], out["valid"] = self._warp(
                images, out["disp"], T, K, src_idx[: n_frames - 1], tgt_idx[: n_frames - 1], native=warp_resolution == "native"
            )
            if back_warp:
                # The same motion seen from its other end: the pose must also fit the depth of
                # its source frame (and frame 0's depth gets a photometric target).
                out["back_warped"], out["back_valid"] = self._warp(
                    images, out["disp"][:1], invert_pose(T), K, tgt_idx[: n_frames - 1], src_idx[: n_frames - 1]
                )
            if successor_warp:
                # Pair 0's backward warp (into frame 0) is not needed: frame 0 is no target.
                inner = list(range(1, n_frames - 1))
                out["succ_warped"], out["succ_valid"] = self._warp(
                    images,
                    out["disp"],
                    invert_pose(T[:, 1:]),
                    K,
                    [t + 1 for t in inner],
                    inner,
                    native=warp_resolution == "native",
                )
            if depth_consistency:
                out["gc_computed"], out["gc_sampled"], out["gc_valid"] = self._depth_pairs(
                    out["depth"][0], T, K, src_idx[: n_frames - 1], tgt_idx[: n_frames - 1]
                )
            if span_warp is not None:
                # The long baselines see rotation and the translation's direction several
                # times larger than one frame's motion (docs/deviations.md, "Long-span view
                # synthesis"); warping with the composed poses trains the consecutive ones,
                # with the direct ones the pose net on larger motions.
                # TC's pairs when it ran (the same spans and window), else computed here.
                span_pairs = [p for ps in (pairs or tc_pairs(n_frames, self.tc_spans, self.tc_window)).values() for p in ps]
                if span_warp != "composed" and not pairs:
                    raise ConfigError("span_warp='direct' or 'both' needs the direct long-span poses of TC (model.use_tc)")
                if span_pairs:
                    src, tgt = [i for i, _ in span_pairs], [j for _, j in span_pairs]
                    motions = []
                    if span_warp in ("composed", "both"):
                        motions.append(_chain(T, src, tgt))
                    if span_warp in ("direct", "both"):
                        motions.append(pose_vec_to_mat(torch.cat([out["tc_direct"][s] for s in pairs], 1)))
                    reps = len(motions)
                    out["span_pairs"] = span_pairs * reps
                    # Finest scale only: the coarse scales are there for the depth's holes,
                    # the long pairs are there for the motion (and cost a warp + SSIM each).
                    out["span_warped"], out["span_valid"] = self._warp(
                        images, out["disp"][:1], torch.cat(motions, 1), K, src * reps, tgt * reps
                    )
        return out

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

    def _warp(
        self,
        images: torch.Tensor,
        disps: list[torch.Tensor],
        T: torch.Tensor,
        K: torch.Tensor,
        src_idx: list[int],
        tgt_idx: list[int],
        native: bool = False,
    ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Frames ``src_idx`` warped into frames ``tgt_idx`` (T: (B, n, 4, 4), ``T_src_tgt``)
        at full resolution, every scale in one call; ``native``: each scale at its own size,
        the source frames area-downsampled to it and K resized (one call per scale)."""
        b, _, _, h, w = images.shape
        n_pairs = len(src_idx)
        n = b * n_pairs
        if native:
            src_full, T_f, K_f = _fold(images[:, src_idx]), _fold(T), _pair_intrinsics(K, n_pairs)
            warped, valid = [], []
            for disp in disps:
                d = _fold(disp[:, tgt_idx]).float()
                size = tuple(d.shape[-2:])
                src = src_full if size == (h, w) else F.interpolate(src_full, size=size, mode="area")
                w_s, v_s = inverse_warp(src, 1.0 / d, T_f, resize_intrinsics(K_f, (h, w), size))
                warped.append(_unfold(w_s, b))
                valid.append(_unfold(v_s, b))
            return warped, valid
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
        warped = [_unfold(x, b) for x in warped.split(n, 0)]
        valid = [_unfold(x, b) for x in valid.split(n, 0)]
        return warped, valid

    @staticmethod
    def _depth_pairs(
        depth: torch.Tensor, T: torch.Tensor, K: torch.Tensor, src_idx: list[int], tgt_idx: list[int]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:func:`savo.geometry.warp_depth` of the pairs (``depth`` (B, L, 1, H, W) at the
        input resolution), each output (B, n_pairs, 1, H, W)."""
        b = depth.shape[0]
        results = warp_depth(
            _fold(depth[:, src_idx]).float(), _fold(depth[:, tgt_idx]).float(), _fold(T), _pair_intrinsics(K, len(src_idx))
        )
        computed, sampled, valid = (_unfold(x, b) for x in results)
        return computed, sampled, valid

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
        disps, depths = self.depth_net(
            image, refined, features=image_features, flow=flow if self.depth_uses_flow else None
        )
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
