"""inverse_warp: known answers, exactness, gradients and input checks (synthetic data)."""

from __future__ import annotations

import pytest
import torch

from savo.geometry import euler_to_matrix, inverse_warp, pose_vec_to_mat

H, W = 12, 16
FX, CX, CY = 20.0, 7.5, 5.5


def _K(b: int = 1, dtype=torch.float64) -> torch.Tensor:
    K = torch.tensor([[FX, 0.0, CX], [0.0, FX, CY], [0.0, 0.0, 1.0]], dtype=dtype)
    return K.expand(b, 3, 3).clone()


def _translation(tx: float = 0.0, ty: float = 0.0, tz: float = 0.0, b: int = 1, dtype=torch.float64) -> torch.Tensor:
    T = torch.eye(4, dtype=dtype).repeat(b, 1, 1)
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = tx, ty, tz
    return T


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_identity_pose_reproduces_image_for_any_depth(dtype):
    g = torch.Generator().manual_seed(0)
    src = torch.rand(2, 3, H, W, generator=g, dtype=dtype)
    depth = torch.rand(2, 1, H, W, generator=g, dtype=dtype) * 80 + 0.5
    warped, valid = inverse_warp(src, depth, torch.eye(4, dtype=dtype).expand(2, 4, 4), _K(2, dtype))
    assert warped.shape == src.shape and valid.shape == (2, 1, H, W)
    assert valid.dtype == dtype and torch.all(valid == 1)
    assert torch.allclose(warped, src, atol=1e-5 if dtype == torch.float32 else 1e-12)


def test_known_translation_shifts_pixels_by_fx_tx_over_z():
    # Source image is a horizontal ramp, so bilinear sampling is exact: a camera moved by
    # tx (T_src_tgt translation) sees the target pixel u at u + fx * tx / z.
    u = torch.arange(W, dtype=torch.float64)
    src = (0.1 * u + 0.3).expand(1, 1, H, W).clone()
    z, tx = 10.0, 1.5
    depth = torch.full((1, 1, H, W), z, dtype=torch.float64)
    warped, valid = inverse_warp(src, depth, _translation(tx=tx), _K())
    shift = FX * tx / z  # 3 pixels
    expected = 0.1 * (u + shift) + 0.3
    inside = (u + shift) <= W - 1
    assert torch.allclose(warped[0, 0][:, inside], expected[inside].expand(H, -1), atol=1e-12)
    assert torch.equal(valid[0, 0], inside.to(torch.float64).expand(H, W))
    # Vertical: ty moves rows by fy * ty / z.
    v = torch.arange(H, dtype=torch.float64)
    src_v = (0.2 * v).reshape(1, 1, H, 1).expand(1, 1, H, W).clone()
    warped_v, valid_v = inverse_warp(src_v, depth, _translation(ty=-1.0), _K())
    rows = (v - 2.0) >= 0
    assert torch.allclose(warped_v[0, 0][rows], (0.2 * (v[rows] - 2.0))[:, None].expand(-1, W), atol=1e-12)
    assert torch.equal(valid_v[0, 0, :, 0], rows.to(torch.float64))


def test_pure_rotation_does_not_depend_on_depth():
    g = torch.Generator().manual_seed(1)
    src = torch.rand(1, 2, H, W, generator=g, dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, :3, :3] = euler_to_matrix(torch.tensor([0.02, -0.03, 0.05], dtype=torch.float64))
    d1 = torch.rand(1, 1, H, W, generator=g, dtype=torch.float64) + 1
    w1, v1 = inverse_warp(src, d1, T, _K())
    w2, v2 = inverse_warp(src, d1 * 37.0, T, _K())
    assert torch.allclose(w1, w2, atol=1e-12) and torch.equal(v1, v2)


def test_points_behind_the_camera_and_missing_depth_are_invalid():
    src = torch.ones(1, 1, H, W, dtype=torch.float64)
    depth = torch.full((1, 1, H, W), 2.0, dtype=torch.float64)
    _, valid = inverse_warp(src, depth, _translation(tz=-3.0), _K())
    assert torch.all(valid == 0)
    depth[0, 0, 3, 4] = 0.0
    _, valid = inverse_warp(src, depth, _translation(tz=0.1), _K())
    assert valid[0, 0, 3, 4] == 0 and valid[0, 0, 6, 8] == 1


def test_padding_modes():
    src = torch.ones(1, 1, H, W, dtype=torch.float64)
    depth = torch.full((1, 1, H, W), 5.0, dtype=torch.float64)
    T = _translation(tx=2.0)  # shifts by 8 pixels: right half samples outside
    zeros, valid = inverse_warp(src, depth, T, _K())
    border, _ = inverse_warp(src, depth, T, _K(), padding_mode="border")
    assert torch.all(zeros[valid == 0] == 0) and torch.all(border == 1)
    with pytest.raises(ValueError, match="padding_mode"):
        inverse_warp(src, depth, T, _K(), padding_mode="wrap")


def test_gradcheck_wrt_src_depth_and_pose_vector():
    g = torch.Generator().manual_seed(2)
    src = torch.rand(1, 1, 5, 6, generator=g, dtype=torch.float64, requires_grad=True)
    depth = (torch.rand(1, 1, 5, 6, generator=g, dtype=torch.float64) * 2 + 3).requires_grad_(True)
    vec = torch.tensor([[0.01, -0.02, 0.015, 0.05, -0.03, 0.08]], dtype=torch.float64, requires_grad=True)
    K = torch.tensor([[[4.0, 0.0, 2.5], [0.0, 4.0, 2.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)

    def warp(s, d, v):
        return inverse_warp(s, d, pose_vec_to_mat(v), K)[0]

    assert torch.autograd.gradcheck(warp, (src, depth, vec), eps=1e-6, atol=1e-6)
    warped, valid = inverse_warp(src, depth, pose_vec_to_mat(vec), K)
    assert not valid.requires_grad and warped.requires_grad


def test_mixed_dtypes_cast_to_image_dtype():
    src = torch.rand(1, 3, H, W)
    warped, valid = inverse_warp(src, torch.ones(1, 1, H, W, dtype=torch.float64) * 4, _translation(), _K())
    assert warped.dtype == torch.float32 and valid.dtype == torch.float32
    assert torch.allclose(warped, src, atol=1e-5)


@pytest.mark.parametrize(
    "src, depth, T, K, match",
    [
        (torch.rand(3, H, W), torch.ones(1, 1, H, W), torch.eye(4)[None], torch.eye(3)[None], "src must have shape"),
        (torch.rand(1, 3, H, W), torch.ones(1, 2, H, W), torch.eye(4)[None], torch.eye(3)[None], "depth_tgt must have shape"),
        (torch.rand(1, 3, H, W), torch.ones(1, 1, H, W + 1), torch.eye(4)[None], torch.eye(3)[None], "to match src"),
        (torch.rand(2, 3, H, W), torch.ones(1, 1, H, W), torch.eye(4)[None], torch.eye(3)[None], "to match src"),
        (torch.rand(1, 3, H, W), torch.ones(1, 1, H, W), torch.eye(4)[None, :3], torch.eye(3)[None], r"T_src_tgt must have shape \(1, 4, 4\)"),
        (torch.rand(2, 3, H, W), torch.ones(2, 1, H, W), torch.eye(4)[None], torch.eye(3).expand(2, 3, 3), r"T_src_tgt must have shape \(2, 4, 4\)"),
        (torch.rand(1, 3, H, W), torch.ones(1, 1, H, W), torch.eye(4)[None], torch.eye(4)[None], r"K must have shape \(1, 3, 3\)"),
        (torch.rand(1, 3, H, W), torch.ones(1, 1, H, W), torch.eye(4)[None], torch.eye(3), r"K must have shape \(1, 3, 3\)"),
    ],
)
def test_shape_errors(src, depth, T, K, match):
    with pytest.raises(ValueError, match=match):
        inverse_warp(src, depth, T, K)


def test_warp_and_compose_keep_float32_under_bf16_autocast():
    # bf16 matmuls would put pixel coordinates of 128-256 on a 1-pixel grid: a 0.3-pixel
    # shift at u ~ 190 would vanish (the cause of the depth collapse of bf16 training).
    from savo.geometry import compose, pose_vec_to_mat

    K = torch.tensor([[[112.0, 0.0, 95.5], [0.0, 112.0, 31.5], [0.0, 0.0, 1.0]]])
    src = torch.rand(1, 3, 64, 192)
    depth = torch.full((1, 1, 64, 192), 5.0)
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 0.3 * 5.0 / 112.0  # 0.3 px everywhere
    expected, _ = inverse_warp(src, depth, T, K)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        warped, _ = inverse_warp(src, depth, T, K)
        small = pose_vec_to_mat(torch.tensor([[0.001, 0.002, 0.003, 0.0101, 0.0203, 1.0007]]))
        product = compose(small, small)
    assert warped.dtype == torch.float32 and product.dtype == torch.float32
    torch.testing.assert_close(warped, expected)
    torch.testing.assert_close(product, pose_vec_to_mat(torch.tensor([[0.001, 0.002, 0.003, 0.0101, 0.0203, 1.0007]])) @ small)


def test_reproject_gives_the_rigid_flow_of_a_sideways_step():
    from savo.geometry.warp import reproject

    # A target 4 m away, the source camera 0.2 m to the right: every pixel lands
    # f * 0.2 / 4 = 2.5 px further left, at the same row and depth.
    K = torch.tensor([[[50.0, 0.0, 15.5], [0.0, 50.0, 11.5], [0.0, 0.0, 1.0]]])
    T = torch.eye(4)[None]
    T[0, 0, 3] = -0.2  # points of the target camera in the source camera's frame
    pix, z = reproject(torch.full((1, 1, 24, 32), 4.0), T, K)
    v, u = torch.meshgrid(torch.arange(24.0), torch.arange(32.0), indexing="ij")
    torch.testing.assert_close(pix[0, ..., 0], u - 2.5)
    torch.testing.assert_close(pix[0, ..., 1], v)
    torch.testing.assert_close(z, torch.full((1, 1, 24, 32), 4.0))
    with pytest.raises(ValueError, match=r"T_src_tgt must have shape"):
        reproject(torch.ones(1, 1, 24, 32), torch.eye(3)[None], K)
