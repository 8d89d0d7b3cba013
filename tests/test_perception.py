"""Perception and curiosity against hand-computed answers: eq. 7 weights, the gain modulation, InfoNCE (eq. 8) in
closed form, eq. 11 bounds and the λ_t schedule of eq. 13."""

import math

import numpy as np
import pytest
import torch

from arm_warp.rl import curiosity, perception


def _fit(modules, loss_of_batch, steps: int = 300, lr: float = 3e-3) -> None:
    """Adam on the parameters of ``modules`` over ``steps`` batches of ``loss_of_batch()``."""
    optimizer = torch.optim.Adam([p for m in modules for p in m.parameters()], lr=lr)
    for _ in range(steps):
        loss = loss_of_batch()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def test_eq7_weights_at_tau_0_1():
    snr = torch.tensor([[1.0, 0.9, 0.5]])
    e = [math.exp(10.0), math.exp(9.0), math.exp(5.0)]
    expected = torch.tensor([[v / sum(e) for v in e]])  # 0.72748, 0.26762, 0.00490
    torch.testing.assert_close(perception.attention_weights(snr), expected)
    torch.testing.assert_close(perception.attention_weights(snr, torch.full((1, 3), 1 / 3)), expected)
    # Gains modulate multiplicatively and the weights still sum to 1.
    gains = torch.tensor([[0.2, 0.5, 0.3]])
    w = perception.attention_weights(snr, gains)
    raw = [b * a for b, a in zip(expected[0].tolist(), gains[0].tolist(), strict=True)]
    torch.testing.assert_close(w, torch.tensor([[v / sum(raw) for v in raw]]))
    # A degraded modality (low SNR) gets almost no weight, as §2.3 describes.
    assert perception.attention_weights(torch.tensor([[0.0, 1.0, 1.0]]))[0, 0] < 1e-4


def test_info_nce_equals_its_closed_form_on_2x2():
    kappa = perception.KAPPA
    eye = torch.eye(2, dtype=torch.float64)
    # Aligned pairs: each row's positive has logit 1/κ, the negative 0.
    assert perception.info_nce(eye, eye).item() == pytest.approx(math.log(1.0 + math.exp(-1.0 / kappa)), rel=1e-5)
    # Crossed pairs: the positive has logit 0, the negative 1/κ.
    crossed = eye.flip(0)
    assert perception.info_nce(eye, crossed).item() == pytest.approx(math.log(1.0 + math.exp(1.0 / kappa)), rel=1e-5)
    # Both samples hold the same object: every column is a positive and the loss vanishes.
    assert perception.info_nce(eye, crossed, torch.tensor([3, 3])).item() == pytest.approx(0.0, abs=1e-6)
    # A general 2x2 case by hand.
    a = torch.nn.functional.normalize(torch.tensor([[1.0, 2.0], [3.0, -1.0]], dtype=torch.float64), dim=1)
    b = torch.nn.functional.normalize(torch.tensor([[0.5, 1.0], [1.0, 1.0]], dtype=torch.float64), dim=1)
    logits = (a @ b.T / kappa).tolist()
    by_hand = sum(-logits[i][i] + math.log(math.exp(logits[i][0]) + math.exp(logits[i][1])) for i in range(2)) / 2
    assert perception.info_nce(a, b).item() == pytest.approx(by_hand, rel=1e-5)


def test_perception_forward_shapes_weights_and_variants():
    torch.manual_seed(0)
    batch = 5
    image, wrench, lidar = torch.rand(batch, 4, 60, 80), torch.randn(batch, 16, 6), torch.rand(batch, 2, 61)
    quality = torch.rand(batch, 3, 4)
    gains = torch.softmax(torch.randn(batch, 3), dim=-1)
    for attention in (True, False):
        model = perception.Perception((4, 60, 80), (16, 6), (2, 61), attention=attention)
        out = model(image, wrench, lidar, quality, gains)
        assert out["fused"].shape == (batch, 64) and out["pose"].shape == (batch, 3)
        assert out["pose_modality"].shape == (batch, 3, 3)
        assert ((out["c_vision"] > 0) & (out["c_vision"] < 1)).all()
        torch.testing.assert_close(out["weights"].sum(-1), torch.ones(batch))
        losses = model.losses(out, torch.randn(batch, 3) * 0.1, torch.arange(batch))
        total = sum(losses.values())
        total.backward()
        assert all(torch.isfinite(v) for v in losses.values())
        rewards = model.modality_rewards(out, torch.zeros(batch, 3))
        assert rewards.shape == (batch, 3) and ((rewards > 0) & (rewards <= 1)).all()


def test_the_fused_feature_is_eq_9_unless_the_gains_modulate_it():
    """f̂ = Σ β_i f_i (eq. 9) whatever the previous gains; with ``gain_fusion`` the gains reweigh it, β α / Σ β α."""
    torch.manual_seed(1)
    batch = 3
    inputs = (torch.rand(batch, 1, 12, 16), torch.randn(batch, 4, 6), torch.rand(batch, 2, 9), torch.rand(batch, 3, 4))
    one_hot = torch.tensor([[1.0, 0.0, 0.0]]).expand(batch, 3)
    for attention in (True, False):
        model = perception.Perception((1, 12, 16), (4, 6), (2, 9), feature_dim=8, attention=attention)
        plain, gated = model(*inputs, torch.full((batch, 3), 1 / 3)), model(*inputs, one_hot)
        torch.testing.assert_close(plain["fused"], gated["fused"])
        if attention:
            beta = torch.softmax(plain["snr"] / perception.TEMPERATURE, dim=-1)
            torch.testing.assert_close(plain["fused"], (beta.unsqueeze(-1) * plain["features"]).sum(1))
        model.gain_fusion = True
        gated = model(*inputs, one_hot)
        if attention:  # all weight on vision: f̂ is f_v
            torch.testing.assert_close(gated["fused"], gated["features"][:, 0])
        assert not torch.allclose(gated["fused"], plain["fused"])


def test_pose_losses_count_only_the_targets_in_the_cameras_view():
    # The env's visibility group: the share of the camera's rays that reach the target, and the realised occlusion.
    visibility = torch.tensor([[0.02, 0.0], [0.0, 0.0], [0.01, 1.0], [0.0, 0.0]])
    assert perception.visible(visibility).tolist() == [True, False, True, False]  # behind an occluder is in view
    batch = 4
    model = perception.Perception((3, 60, 80), (16, 6), (2, 61))
    out = {
        "pose": torch.zeros(batch, 3),
        "pose_modality": torch.zeros(batch, 3, 3),
        "z_vision": torch.eye(batch, 32),
        "z_force": torch.eye(batch, 32),
        "c_vision": torch.full((batch,), 0.5),
    }
    target = torch.tensor([[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0], [0.4, 0.0, 0.0]])
    visible = torch.tensor([True, False, True, False])
    losses = model.losses(out, target, None, visible)
    # Zero predictions: each row's MSE is x² / 3; over the visible rows 0.1 and 0.3, (0.01 + 0.09) / 3 / 2.
    assert losses["pose"].item() == pytest.approx((0.01 + 0.09) / 6)
    assert losses["pose_modality"].item() == pytest.approx((0.01 + 0.09) / 6)
    assert model.losses(out, target)["pose"].item() == pytest.approx((0.01 + 0.04 + 0.09 + 0.16) / 12)
    assert model.losses(out, target, None, torch.zeros(batch, dtype=torch.bool))["pose"].item() == 0.0


def test_intrinsic_reward_bounds_and_schedule():
    errors = torch.tensor([0.0, 1e-3, 1.0, 5.0, 10.0], dtype=torch.float64)
    r = curiosity.intrinsic_reward(errors)
    assert r[0] == 0.0 and (r.diff() > 0).all() and (r < curiosity.ETA).all()  # 0 ≤ R_int < η, increasing
    assert curiosity.intrinsic_reward(torch.tensor([1e6], dtype=torch.float64)).item() <= curiosity.ETA  # saturates
    assert r[2].item() == pytest.approx(0.1 * (1 - math.exp(-1.0)))
    assert curiosity.curiosity_weight(0) == 0.5
    assert curiosity.curiosity_weight(10_000) == pytest.approx(0.5 * math.exp(-1.0))
    module = curiosity.ForwardCuriosity(8, 9)
    assert module.weight_at(20_000) == pytest.approx(0.5 * math.exp(-2.0))
    assert module.weight_at(torch.tensor(20_000.0)).item() == pytest.approx(0.5 * math.exp(-2.0))


def test_forward_model_learns_a_linear_dynamics():
    torch.manual_seed(0)
    module = curiosity.ForwardCuriosity(4, 2, hidden_dims=(64,), learning_rate=3e-3)
    matrix = torch.randn(6, 4) * 0.5

    def batch():
        s, a = torch.randn(256, 4), torch.randn(256, 2)
        return s, a, torch.cat([s, a], dim=1) @ matrix

    s, a, s_next = batch()
    before = module.intrinsic(s, a, s_next).mean()
    for _ in range(300):
        module.update(*batch())
    after = module.intrinsic(s, a, s_next).mean()
    assert after < 0.3 * before  # a state it has learned to predict stops paying


def test_attention_starts_uniform_and_learns_the_informative_modality():
    """β = 1/3 at initialisation whatever the statistics; trained on a pose target that only the image carries (the
    F/T and lidar inputs are noise), the weight moves to vision."""
    torch.manual_seed(0)
    model = perception.Perception((1, 16, 16), (4, 6), (2, 9), feature_dim=16)
    batch = 64

    def data():
        target = torch.rand(batch, 3) * 0.2 - 0.1
        image = torch.zeros(batch, 1, 16, 16)
        for i, (x, y) in enumerate(((target[:, :2] + 0.1) * 75).long().tolist()):  # a bright 2×2 spot at the target
            image[i, 0, y : y + 2, x : x + 2] = 1.0
        image[:, 0] += target[:, 2].view(-1, 1, 1) * 5.0  # the depth as the brightness of the whole image
        quality = torch.rand(batch, 3, 4) * torch.tensor([1.0, 20.0, 3.0, 1.0])
        return image, torch.randn(batch, 4, 6), torch.rand(batch, 2, 9), quality, target

    gains = torch.full((batch, 3), 1 / 3)
    image, wrench, lidar, quality, _ = data()
    weights = model(image, wrench, lidar, quality, gains)["weights"]
    torch.testing.assert_close(weights, torch.full((batch, 3), 1 / 3))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(60):
        image, wrench, lidar, quality, target = data()
        out = model(image, wrench, lidar, quality, gains)
        loss = torch.nn.functional.mse_loss(out["pose"], target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    weights = model(*data()[:4], gains)["weights"].mean(0)
    assert weights[0] > 0.6, weights


def test_vision_feature_locates_a_spot_anywhere_in_the_image():
    """f_v's spatial-softmax keypoints carry where a response lies: a linear read-out of the feature, trained briefly,
    finds a 3×3 spot 0.1 m nearer than a plane at a random place of a 24×32 depth image. (With the channel means
    alone, or with zero padding, the same training ends near the 0.82 of guessing the centre.)"""
    torch.manual_seed(0)
    encoder = perception.VisionEncoder(1, 24, 32, 16)
    head = torch.nn.Linear(16, 2)

    def data(batch=64):
        where = torch.rand(batch, 2) * 2.0 - 1.0  # spot centre, x and y in [-1, 1]
        cols = ((where[:, 0] + 1.0) / 2.0 * 29).long()
        rows = ((where[:, 1] + 1.0) / 2.0 * 21).long()
        image = torch.full((batch, 1, 24, 32), 0.5)  # a plane at 0.5 m, the spot 0.1 m nearer
        for i, (r, c) in enumerate(zip(rows.tolist(), cols.tolist(), strict=True)):
            image[i, 0, r : r + 3, c : c + 3] = 0.4
        return image, torch.stack([(cols + 1) / 30.5 * 2 - 1, (rows + 1) / 22.5 * 2 - 1], dim=-1)

    def loss():
        image, where = data()
        return torch.nn.functional.mse_loss(head(encoder(image)[0]), where)

    _fit((encoder, head), loss)
    image, where = data(256)
    with torch.no_grad():
        rmse = (head(encoder(image)[0]) - where).pow(2).sum(-1).mean().sqrt().item()
    # Predicting the centre errs by sqrt(2/3) = 0.82 on this uniform spread.
    assert rmse < 0.25, rmse


def test_the_flat_readout_alone_reads_a_bars_direction():
    """Without ``flat`` f_v keeps the parameters that checkpoints hold (its convolutions and a projection of the 3d
    summaries and d̄); with it, trained through the flattened map alone (the projection's columns of the keypoints,
    means and d̄ held at zero), a linear read-out of the feature finds the direction of a 14×3-pixel bar 0.1 m nearer
    than a plane, anywhere near the centre of a 24×32 depth image, as (cos 2θ, sin 2θ): a median error under 5°
    (predicting nothing errs by 45°)."""
    d = 16
    plain = perception.VisionEncoder(1, 24, 32, d)
    assert {k.split(".")[0] for k in plain.state_dict()} == {"conv", "out"} and plain.out.in_features == 3 * d + 1
    torch.manual_seed(0)
    encoder, head = perception.VisionEncoder(1, 24, 32, d, flat=True), torch.nn.Linear(d, 2)
    assert encoder.out.in_features == 4 * d + 1
    keep = torch.zeros_like(encoder.out.weight)
    keep[:, 3 * d + 1 :] = 1.0
    with torch.no_grad():
        encoder.out.weight.mul_(keep)
    encoder.out.weight.register_hook(lambda grad: grad * keep)
    generator = torch.Generator().manual_seed(0)
    ys, xs = torch.meshgrid(torch.arange(24.0), torch.arange(32.0), indexing="ij")

    def data(batch=64):
        u = torch.rand(batch, 3, generator=generator)
        theta = u[:, 0] * math.pi
        dx, dy = xs - (16 + (u[:, 1, None, None] - 0.5) * 8), ys - (12 + (u[:, 2, None, None] - 0.5) * 6)
        c, s = torch.cos(theta)[:, None, None], torch.sin(theta)[:, None, None]
        bar = ((dx * c + dy * s).abs() < 7) & ((dy * c - dx * s).abs() < 1.5)
        return torch.where(bar, 0.4, 0.5).unsqueeze(1), theta

    def loss():
        image, theta = data()
        target = torch.stack([torch.cos(2 * theta), torch.sin(2 * theta)], dim=-1)
        return torch.nn.functional.mse_loss(head(encoder(image)[0]), target)

    _fit((encoder, head), loss)
    image, theta = data(256)
    with torch.no_grad():
        p = head(encoder(image)[0])
    error = torch.rad2deg(torch.atan2(p[:, 1], p[:, 0]) - 2 * theta).remainder(360.0)
    error = torch.minimum(error, 360.0 - error) / 2
    assert error.median() < 5.0, error.median()
    assert encoder.out.weight[:, : 3 * d + 1].abs().max() == 0.0


def test_the_orientation_error_counts_the_smallest_angle_under_the_objects_symmetry():
    """Turns worked by hand: 90° about z is no error for a cube, a square prism or a cylinder but 90° for a polyhedron;
    90° about x is no error for a cube only; 30° about z is 30° for all but the cylinder; a 6-D vector gives a
    rotation; Warp's (x, y, z, w) quaternions give scipy's matrices."""
    from scipy.spatial.transform import Rotation

    from arm_warp.rl.perception import orientation_error_deg, quaternion_matrix, rotation_from_6d
    from arm_warp.sim.scene import SYMMETRY_AXIAL, SYMMETRY_CUBE, SYMMETRY_NONE, SYMMETRY_SQUARE

    symmetries = torch.tensor([SYMMETRY_NONE, SYMMETRY_AXIAL, SYMMETRY_SQUARE, SYMMETRY_CUBE])
    true = Rotation.from_euler("xyz", [0.3, -0.2, 1.1])
    expected = {"z90": [90, 0, 0, 0], "x90": [90, 90, 90, 0], "z30": [30, 0, 30, 30], "none": [0, 0, 0, 0]}
    turns = {"z90": ("z", 90), "x90": ("x", 90), "z30": ("z", 30), "none": ("z", 0)}
    for name, (axis, degrees) in turns.items():
        predicted = (true * Rotation.from_euler(axis, degrees, degrees=True)).as_matrix()
        rotation = torch.tensor(predicted, dtype=torch.float64).expand(4, 3, 3)
        quaternion = torch.tensor(true.as_quat(), dtype=torch.float64).expand(4, 4)
        error = orientation_error_deg(rotation, quaternion, symmetries)
        np.testing.assert_allclose(error.numpy(), expected[name], atol=1e-4, err_msg=name)
    np.testing.assert_allclose(quaternion_matrix(torch.tensor(true.as_quat()[None])).numpy()[0], true.as_matrix())
    r = rotation_from_6d(torch.randn(16, 6, generator=torch.Generator().manual_seed(0)))
    np.testing.assert_allclose((r.transpose(1, 2) @ r).numpy(), np.broadcast_to(np.eye(3), (16, 3, 3)), atol=1e-5)
    np.testing.assert_allclose(torch.det(r).numpy(), 1.0, atol=1e-5)


def test_symlog_inputs_read_the_wrench_and_the_means_through_symlog():
    """symlog(±(e − 1)) = ±1, symlog(0) = 0; a perception with ``symlog_inputs`` on a wrench w and means μ gives what
    the same weights give without it on symlog(w) and symlog(μ)."""
    e1 = math.e - 1.0
    torch.testing.assert_close(perception.symlog(torch.tensor([-e1, 0.0, e1])), torch.tensor([-1.0, 0.0, 1.0]))
    torch.manual_seed(0)
    plain = perception.Perception((1, 12, 16), (4, 6), (2, 9), feature_dim=8)
    squashed = perception.Perception((1, 12, 16), (4, 6), (2, 9), feature_dim=8, symlog_inputs=True)
    squashed.load_state_dict(plain.state_dict())
    for g in (*plain.g_snr, *squashed.g_snr):  # SNRs that depend on the statistics
        torch.nn.init.constant_(g[-1].weight, 0.5)
    image, lidar = 0.5 + 0.02 * torch.rand(3, 1, 12, 16), torch.rand(3, 2, 9)
    wrench, quality = 40.0 * torch.randn(3, 4, 6), torch.rand(3, 3, 4) * 20.0
    compressed = quality.clone()
    compressed[..., 0] = perception.symlog(quality[..., 0])
    a = squashed(image, wrench, lidar, quality)
    b = plain(image, perception.symlog(wrench), lidar, compressed)
    for key in ("fused", "snr", "weights"):
        torch.testing.assert_close(a[key], b[key])
