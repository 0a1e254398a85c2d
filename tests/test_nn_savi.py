import dataclasses
import json
from pathlib import Path

import pytest
import torch

from lerobot_slotwm.nn.savi import SAVi, SAViConfig, position_loss, reconstruction_loss, saturation

PAPER_CONFIGS = Path(__file__).parents[1] / "configs" / "paper"


def tiny_config(**overrides) -> SAViConfig:
    sizes = dict(
        num_slots=3,
        slot_dim=16,
        image_size=16,
        encoder_channels=8,
        encoder_mlp_dim=16,
        slot_mlp_dim=32,
        init_mlp_dim=16,
        predictor_num_heads=2,
        predictor_ff_dim=32,
        predictor_lstm_dim=16,
        decoder_channels=8,
        clip_len=3,
    )
    sizes.update(overrides)
    return SAViConfig(**sizes)


def moving_squares_video(batch_size: int, num_frames: int, size: int, seed: int = 0) -> torch.Tensor:
    """Grey background with a red and a blue square that move one pixel per frame; in [-1, 1]."""
    generator = torch.Generator().manual_seed(seed)
    video = torch.full((batch_size, num_frames, 3, size, size), -0.5)
    for b in range(batch_size):
        corners = torch.randint(0, size // 2, (2, 2), generator=generator)
        for t in range(num_frames):
            for colour, (y, x) in zip(((1.0, -1.0, -1.0), (-1.0, -1.0, 1.0)), corners.tolist(), strict=True):
                y, x = min(y + t, size - 4), min(x + t, size - 4)
                video[b, t, :, y : y + 4, x : x + 4] = torch.tensor(colour)[:, None, None]
    return video


def square_positions(video: torch.Tensor) -> torch.Tensor:
    """(B, T, 2, 2): the (y, x) centre in [0, 1] of the red and of the blue square of `moving_squares_video`."""
    size = video.shape[-1]
    pixel_centres = (torch.arange(size, dtype=torch.float32) + 0.5) / size
    rows, columns = torch.meshgrid(pixel_centres, pixel_centres, indexing="ij")
    red = (video[:, :, 0] == 1.0) & (video[:, :, 2] == -1.0)
    blue = (video[:, :, 0] == -1.0) & (video[:, :, 2] == 1.0)
    masks = torch.stack([red, blue], dim=2).float()  # (B, T, 2, H, W)
    area = masks.sum(dim=(-2, -1))
    return torch.stack([(masks * rows).sum(dim=(-2, -1)) / area, (masks * columns).sum(dim=(-2, -1)) / area], dim=-1)


def test_paper_rules_for_strides_and_broadcast_size():
    assert SAViConfig().resolved_encoder_strides == (1, 1, 1, 1)
    assert SAViConfig().resolved_broadcast_size == 8
    at_128 = SAViConfig(image_size=128)
    assert at_128.resolved_encoder_strides == (2, 1, 1, 1)
    assert at_128.resolved_broadcast_size == 16
    assert at_128.feature_grid_size == 64
    assert SAViConfig(encoder_strides=(2, 1, 1, 1)).feature_grid_size == 32


def test_configs_paper_savi_is_the_papers_at_128_px_and_runs():
    """configs/paper/ trains the paper's SAVi on 128 x 128 frames: the stride-2 first conv of its encoder table, so
    slot attention sees a 64 x 64 grid, and the 16 x 16 broadcast grid of its decoder table, doubled three times to
    128. Every stage's file gives the same SAVi (a later stage refuses another)."""
    sections = [json.loads(path.read_text())["policy"]["savi"] for path in sorted(PAPER_CONFIGS.glob("*.json"))]
    assert len(sections) == 3 and all(section == sections[0] for section in sections)
    config = SAViConfig(**sections[0])
    assert (config.image_size, config.num_slots, config.slot_dim, config.num_conditioned_slots) == (128, 6, 128, 0)
    assert config.resolved_encoder_strides == (2, 1, 1, 1) and config.feature_grid_size == 64
    assert (config.resolved_broadcast_size, config.resolved_decoder_resolution) == (16, 128)
    torch.manual_seed(0)
    model = SAVi(config).eval()
    doublings = [layer for layer in model.decoder.convs if getattr(layer, "stride", None) == (2, 2)]
    assert len(doublings) == 3
    video = moving_squares_video(1, 2, 128)
    with torch.no_grad():
        out = model(video)
    assert out["recon"].shape == video.shape and out["masks"].shape == (1, 2, 6, 1, 128, 128)
    assert out["attention"].shape == (1, 2, 6, 64 * 64)
    assert torch.isfinite(out["loss"])


@pytest.mark.parametrize("predictor_lstm", [True, False])
def test_shapes(predictor_lstm):
    config = tiny_config(predictor_lstm=predictor_lstm)
    model = SAVi(config)
    video = moving_squares_video(2, 3, 16)
    out = model(video)
    assert out["slots"].shape == (2, 3, 3, 16)
    assert out["attention"].shape == (2, 3, 3, 16 * 16)
    assert out["recon"].shape == video.shape
    assert out["masks"].shape == (2, 3, 3, 1, 16, 16)
    assert out["loss"].ndim == 0

    state = model.initial_state(2)
    assert state.is_first and state.slots.shape == (2, 3, 16)
    slots, attention, state = model.step(video[:, 0], state)
    assert slots.shape == (2, 3, 16) and attention.shape == (2, 3, 256) and not state.is_first
    if predictor_lstm:
        assert state.lstm_hidden.shape == (2 * 3, 16)
    else:
        assert state.lstm_hidden is None


def test_strided_encoder_shrinks_the_attention_grid():
    model = SAVi(tiny_config(image_size=32, encoder_strides=(2, 1, 1, 1)))
    out = model(moving_squares_video(1, 2, 32))
    assert out["attention"].shape == (1, 2, 3, 16 * 16)
    assert out["recon"].shape == (1, 2, 3, 32, 32)


def test_attention_is_a_softmax_over_slots_and_masks_sum_to_one():
    model = SAVi(tiny_config())
    out = model(moving_squares_video(2, 2, 16))
    assert torch.allclose(out["attention"].sum(dim=2), torch.ones(2, 2, 256), atol=1e-5)
    assert not torch.allclose(out["attention"].sum(dim=3), torch.ones(2, 2, 3), atol=1e-2)
    assert torch.allclose(out["masks"].sum(dim=2), torch.ones(2, 2, 1, 16, 16), atol=1e-5)


def test_predictor_runs_before_every_frame_but_the_first():
    torch.manual_seed(0)
    model = SAVi(tiny_config())
    video = moving_squares_video(1, 3, 16)
    with torch.no_grad():
        before = model.encode(video)
        for parameter in model.predictor.parameters():
            parameter.add_(0.5)
        after = model.encode(video)
    assert torch.allclose(before[:, 0], after[:, 0])
    assert not torch.allclose(before[:, 1], after[:, 1], atol=1e-4)


def test_encoding_is_causal_over_time():
    model = SAVi(tiny_config())
    video = moving_squares_video(1, 3, 16)
    changed = video.clone()
    changed[:, 2] = 1.0
    with torch.no_grad():
        slots, slots_changed = model.encode(video), model.encode(changed)
    assert torch.allclose(slots[:, :2], slots_changed[:, :2])
    assert not torch.allclose(slots[:, 2], slots_changed[:, 2], atol=1e-4)


def test_decode_accepts_any_leading_dims():
    model = SAVi(tiny_config())
    recon, masks = model.decode(torch.randn(3, 16))
    assert recon.shape == (3, 16, 16) and masks.shape == (3, 1, 16, 16)
    recon, masks = model.decode(torch.randn(2, 4, 5, 3, 16))
    assert recon.shape == (2, 4, 5, 3, 16, 16) and masks.shape == (2, 4, 5, 3, 1, 16, 16)


def test_a_lower_resolution_decoder_draws_fewer_pixels_and_upsamples_to_the_image_size():
    full, low = SAVi(tiny_config()), SAVi(tiny_config(decoder_resolution=8))
    assert len(low.decoder.convs) == len(full.decoder.convs) - 2  # one stride-2 layer (and its ReLU) fewer
    recon, masks = low.decode(torch.randn(2, 3, 16))
    assert recon.shape == (2, 3, 16, 16) and masks.shape == (2, 3, 1, 16, 16)
    assert torch.allclose(masks.sum(dim=-4), torch.ones(2, 1, 16, 16))


def test_wrong_image_size_is_a_clear_error():
    model = SAVi(tiny_config())
    with pytest.raises(ValueError, match="SAVi was built for 16x16 images, got 24x24"):
        model(torch.zeros(1, 2, 3, 24, 24))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\).*got shape \(1, 1, 16, 16\)"):
        model.step(torch.zeros(1, 1, 16, 16), model.initial_state(1))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (dict(image_size=18, encoder_strides=(2, 2, 1, 1)), "not divisible by the product of encoder_strides"),
        (dict(decoder_broadcast_size=3), "must be a power of two"),
        (dict(predictor_num_heads=3), "divisible by predictor_num_heads=3"),
        (dict(decoder_resolution=32), "decoder_resolution must be between 1 and image_size=16"),
        (dict(num_conditioned_slots=4), "num_conditioned_slots must be between 0 and num_slots=3, got 4"),
        (dict(position_loss_weight=1.0), "position_loss_weight needs num_conditioned_slots > 0"),
    ],
)
def test_bad_config_is_a_clear_error(overrides, message):
    with pytest.raises(ValueError, match=message):
        tiny_config(**overrides).validate()


def test_reconstruction_loss_falls_when_overfitting_a_tiny_batch():
    torch.manual_seed(0)
    model = SAVi(tiny_config())
    video = moving_squares_video(2, 3, 16)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = model(video)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.3 * losses[0], losses


# --- the conditional variant and the loss options -----------------------------------------------------------------


def test_conditioned_first_slots_come_from_the_positions_and_not_from_later_frames():
    torch.manual_seed(0)
    model = SAVi(tiny_config(num_conditioned_slots=2))
    assert model.initial_slots.latents.shape == (1, 1, 16)  # only the unconditioned slot is learned
    video = moving_squares_video(1, 3, 16)
    positions = square_positions(video)[:, 0]  # (1, 2, 2)
    moved = positions.flip(1)  # the two squares' positions swapped
    later_frame_changed = video.clone()
    later_frame_changed[:, 2] = 1.0
    with torch.no_grad():
        start, start_moved = model.initial_state(1, positions).slots, model.initial_state(1, moved).slots
        slots = model.encode(video, positions)
        assert not torch.allclose(start[:, :2], start_moved[:, :2], atol=1e-4)
        assert torch.equal(start[:, 2], start_moved[:, 2])  # the learned slot does not read the positions
        assert not torch.allclose(slots[:, 0], model.encode(video, moved)[:, 0], atol=1e-4)
        assert torch.allclose(slots[:, 0], model.encode(later_frame_changed, positions)[:, 0])


def test_conditioned_savi_without_or_with_wrongly_shaped_positions_is_a_clear_error():
    model = SAVi(tiny_config(num_conditioned_slots=2))
    video = moving_squares_video(1, 3, 16)
    with pytest.raises(ValueError, match=r"num_conditioned_slots=2.*positions of shape \(B, 2, 2\) is required"):
        model.encode(video)
    with pytest.raises(ValueError, match=r"positions of shape \(B=1, 2, 2\).*got \(1, 3, 2\)"):
        model.initial_state(1, torch.zeros(1, 3, 2))
    with pytest.raises(ValueError, match=r"positions of shape \(B=1, 3, 2, 2\).*got \(1, 2, 2\)"):
        model(video, square_positions(video)[:, 0])  # training needs every frame's positions


def test_saturation_weight_makes_an_error_on_a_coloured_pixel_cost_more_than_on_a_grey_one():
    video = torch.full((1, 1, 3, 16, 16), 0.0)  # mid grey
    video[..., 4, 4] = torch.tensor([1.0, -1.0, -1.0])  # one pure red pixel
    assert saturation(video)[..., 0, 4, 4].item() == pytest.approx(1.0)
    assert saturation(video)[..., 0, 8, 8].item() == pytest.approx(0.0)

    def loss_with_error_at(model, row, column):
        reconstruction = video.clone()
        reconstruction[..., row, column] += 0.1
        model.decode = lambda slots: (reconstruction, torch.ones(1, 1, 3, 1, 16, 16) / 3)
        return model(video)["loss"].item()

    plain, weighted = SAVi(tiny_config()), SAVi(tiny_config(saturation_loss_weight=4.0))
    assert loss_with_error_at(plain, 4, 4) == pytest.approx(loss_with_error_at(plain, 8, 8))
    # Both errors are in one frame, so its normalisation cancels: the ratio is (1 + 4 * 1) / (1 + 4 * 0).
    assert loss_with_error_at(weighted, 4, 4) == pytest.approx(5 * loss_with_error_at(weighted, 8, 8))


def test_the_losses_are_per_frame_and_the_training_loss_is_their_weighted_sum():
    torch.manual_seed(0)
    reconstruction, target = torch.rand(2, 2, 3, 3, 8, 8) * 2 - 1
    loss = reconstruction_loss(reconstruction, target)
    assert loss.shape == (2, 3)
    assert torch.allclose(loss[1, 2], (reconstruction[1, 2] - target[1, 2]).pow(2).mean())
    # The pixel weight is normalised per frame: a constant one changes nothing.
    assert torch.allclose(reconstruction_loss(reconstruction, target, torch.full((2, 3, 1, 8, 8), 7.0)), loss)
    model = SAVi(tiny_config(num_conditioned_slots=2, position_loss_weight=0.5))
    video = moving_squares_video(2, 3, 16)
    positions = square_positions(video)
    with torch.no_grad():
        out = model(video, positions)
    assert torch.allclose(out["recon_error"], reconstruction_loss(out["recon"], video))
    assert torch.allclose(out["position_error"], position_loss(model.read_locations(out["slots"]), positions))
    assert torch.allclose(out["frame_loss"], out["recon_error"] + 0.5 * out["position_error"])
    assert torch.allclose(out["loss"], out["frame_loss"].mean())


def test_position_loss_falls_with_the_reconstruction_when_overfitting_a_tiny_batch():
    torch.manual_seed(0)
    model = SAVi(tiny_config(num_conditioned_slots=2, position_loss_weight=1.0))
    video = moving_squares_video(2, 3, 16)
    positions = square_positions(video)  # (2, 3, 2, 2): every frame's, which the read-out is asked for
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses, position_errors = [], []
    for _ in range(40):
        out = model(video, positions)
        optimizer.zero_grad()
        out["loss"].backward()
        optimizer.step()
        losses.append(out["loss"].item())
        position_errors.append(out["position_error"].mean().item())
    assert out["position_error"].shape == out["recon_error"].shape == (2, 3)
    assert losses[-1] < 0.5 * losses[0], losses  # 0.19-0.38 over torch seeds 0-3
    assert position_errors[-1] < 0.3 * position_errors[0], position_errors  # 0.04-0.14
    assert model.read_locations(out["slots"][0, 0]).shape == (2, 2)
    with pytest.raises(ValueError, match="read_locations needs a SAVi trained with SAViConfig.position_loss_weight"):
        SAVi(tiny_config(num_conditioned_slots=2)).read_locations(out["slots"])


# --- position tracking --------------------------------------------------------------------------------------------


def test_tracked_slot_attends_near_its_position_and_moves_to_its_attention_centroid():
    torch.manual_seed(0)
    model = SAVi(tiny_config(num_conditioned_slots=2, position_tracking=True, tracking_width=0.08))
    video = moving_squares_video(1, 1, 16)
    positions = torch.tensor([[[0.2, 0.2], [0.8, 0.7]]])
    with torch.no_grad():
        _, attention, state = model.step(video[:, 0], model.initial_state(1, positions))
    centres = model.slot_attention.pixel_centres  # (N, 2) at the encoder's 16 x 16 grid
    # The Gaussian prior leaves slot 0 no share of the pixels more than 4 widths from (0.2, 0.2)...
    far = (centres - positions[0, 0]).norm(dim=-1) > 4 * 0.08
    assert attention[0, 0, far].max() < 1e-3
    # ...and its tracked position is the centroid of what it attended to.
    weights = (attention[0, :2] + 1e-6) / (attention[0, :2] + 1e-6).sum(dim=-1, keepdim=True)
    assert torch.allclose(state.positions[0], weights @ centres, atol=1e-5)
    assert (state.positions[0, 0] - positions[0, 0]).abs().max() < 0.1
    # Without tracking the same weights give slot 0 pixels anywhere.
    untracked = SAVi(tiny_config(num_conditioned_slots=2))
    untracked.load_state_dict(model.state_dict())
    with torch.no_grad():
        _, attention, state = untracked.step(video[:, 0], untracked.initial_state(1, positions))
    assert state.positions is None
    assert attention[0, 0, far].max() > 0.1


def test_tracked_positions_learn_to_follow_moving_objects():
    torch.manual_seed(0)
    model = SAVi(tiny_config(num_conditioned_slots=2, position_loss_weight=1.0, position_tracking=True,
                             tracking_width=0.1, clip_len=5))  # fmt: skip
    video = moving_squares_video(4, 5, 16)
    positions = square_positions(video)  # the squares move 4 pixels (0.25) by the last frame
    standing_still = (positions[:, :1] - positions)[:, -1].pow(2).mean().item()
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(60):
        out = model(video, positions)
        optimizer.zero_grad()
        out["loss"].backward()
        optimizer.step()
    with torch.no_grad():
        out = model(video, positions)
    assert out["tracked_positions"].shape == (4, 5, 2, 2)
    assert out["tracking_error"].shape == (4, 5)
    # 0.0002-0.0025 over torch seeds 0-3, against 0.0625 for positions that stay where the squares started.
    assert out["tracking_error"][:, -1].mean() < 0.1 * standing_still


def test_position_tracking_needs_conditioned_slots_and_a_positive_width():
    with pytest.raises(ValueError, match="position_tracking needs num_conditioned_slots > 0"):
        tiny_config(position_tracking=True).validate()
    with pytest.raises(ValueError, match="tracking_width must be > 0, got 0.0"):
        tiny_config(num_conditioned_slots=1, position_tracking=True, tracking_width=0.0).validate()


def test_a_batch_goes_on_without_its_last_videos_and_keeps_the_others_slots():
    """What extract-slots does when a batch's shorter episodes end: `state.first(n)` drops the batch's last videos
    (slots, LSTM rows, tracked positions) and the first n go on exactly as in the full batch."""
    torch.manual_seed(0)
    model = SAVi(tiny_config(num_conditioned_slots=2, position_tracking=True)).eval()
    video = moving_squares_video(3, 4, 16)
    positions = square_positions(video)[:, 0]
    with torch.no_grad():
        full = model.encode(video, positions)
        state = model.initial_state(3, positions)
        for t in range(2):
            _, _, state = model.step(video[:, t], state)
        state = state.first(2)
        assert state.lstm_hidden.shape[0] == 2 * 3 and state.positions.shape[0] == 2
        for t in range(2, 4):
            slots, _, state = model.step(video[:2, t], state)
            assert torch.allclose(slots, full[:2, t], atol=1e-6)
    assert not torch.allclose(full[0, 3], full[2, 3], atol=1e-4)  # the videos' slots differ: the check can tell


def test_static_learned_slots_keep_their_initial_state_in_every_frame_but_still_win_pixels():
    torch.manual_seed(0)
    model = SAVi(tiny_config(num_conditioned_slots=2, static_learned_slots=True))
    video = moving_squares_video(2, 4, 16)
    positions = square_positions(video)
    out = model(video, positions)
    initial = model.initial_state(2, positions[:, 0]).slots
    for t in range(4):
        assert torch.equal(out["slots"][:, t, 2], initial[:, 2])  # neither the predictor nor attention moved it
        assert not torch.allclose(out["slots"][:, t, :2], initial[:, :2], atol=1e-4)
    assert out["attention"][:, :, 2].sum() > 0.05 * out["attention"].sum()  # it still competes for the pixels
    out["loss"].backward()
    assert model.initial_slots.latents.grad.abs().sum() > 0  # the static slot's state is still learned
    moving = SAVi(tiny_config(num_conditioned_slots=2))
    moving.load_state_dict(model.state_dict())
    with torch.no_grad():
        assert not torch.allclose(moving.encode(video, positions[:, 0])[:, 1:, 2], initial[:, None, 2], atol=1e-4)


def test_static_learned_slots_need_conditioned_and_learned_slots():
    for num_conditioned in (0, 3):
        with pytest.raises(
            ValueError, match=f"static_learned_slots needs.*between 1 and num_slots - 1 = 2, got {num_conditioned}"
        ):
            tiny_config(num_conditioned_slots=num_conditioned, static_learned_slots=True).validate()


def test_the_static_slot_draws_the_given_background_and_only_where_its_mask_is():
    torch.manual_seed(0)
    config = tiny_config(num_conditioned_slots=2, static_learned_slots=True, static_slot_background=True)
    model = SAVi(config)
    slots = torch.randn(2, 4, 3, 16)
    before, masks = model.decode(slots)
    background = torch.rand(3, 16, 16) * 2 - 1
    model.set_background(background)
    after, same_masks = model.decode(slots)
    assert torch.equal(masks, same_masks)  # the picture is the static slot's colours, not its mask
    assert torch.allclose(after - before, masks[..., 2, :, :, :] * background, atol=1e-6)
    restored = SAVi(config)
    restored.load_state_dict(model.state_dict())  # the checkpoint keeps the picture
    assert torch.equal(restored.background, background)
    with pytest.raises(ValueError, match=r"needs a \(3, 16, 16\) image, got \(3, 8, 8\)"):
        model.set_background(torch.zeros(3, 8, 8))
    with pytest.raises(ValueError, match=r"in \[-1, 1\]"):
        model.set_background(torch.full((3, 16, 16), 2.0))
    with pytest.raises(ValueError, match="static_slot_background=True"):
        SAVi(tiny_config()).set_background(background)


def test_a_static_slot_background_needs_one_static_learned_slot():
    for overrides in (dict(num_conditioned_slots=2), dict(num_conditioned_slots=1, static_learned_slots=True)):
        with pytest.raises(ValueError, match="static_slot_background needs static_learned_slots=True and exactly one"):
            tiny_config(static_slot_background=True, **overrides).validate()


def test_the_foreground_weight_counts_an_error_off_the_empty_scene_more_than_one_on_it():
    config = tiny_config(num_conditioned_slots=2, static_learned_slots=True, static_slot_background=True)
    video = moving_squares_video(1, 3, 16)
    positions = square_positions(video)
    red = (video[0, 0, 0] == 1.0).nonzero()[0].tolist()  # a pixel of the red square in the first frame

    def loss_with_an_error_at(model, row, column):
        reconstruction = video.clone()
        reconstruction[0, 0, :, row, column] += 0.5

        def decode(slots):
            return reconstruction, torch.full((*slots.shape[:-1], 1, 16, 16), 1 / 3)

        model.decode = decode
        return model(video, positions)["frame_loss"][0, 0].item()

    for weight in (0.0, 10.0):
        model = SAVi(dataclasses.replace(config, foreground_loss_weight=weight))
        model.set_background(torch.full((3, 16, 16), -0.5))  # the video's grey board
        on_square, on_board = loss_with_an_error_at(model, *red), loss_with_an_error_at(model, 15, 0)
        if weight:
            assert on_square > 5 * on_board
        else:
            assert on_square == pytest.approx(on_board)
    with pytest.raises(ValueError, match="foreground_loss_weight needs static_slot_background=True"):
        tiny_config(foreground_loss_weight=1.0).validate()


# --- first slots found in the pixels ------------------------------------------------------------------------------


def pixel_located_savi() -> SAVi:
    """Two blocks (the red and the blue square) and a 'pusher', found in the first frame against a grey background."""
    torch.manual_seed(0)
    config = tiny_config(num_slots=4, num_conditioned_slots=3, static_learned_slots=True, static_slot_background=True,
                         position_tracking=True, first_slots_from_pixels=True)  # fmt: skip
    model = SAVi(config)
    model.set_background(torch.full((3, 16, 16), -0.5))  # moving_squares_video's background
    return model


def test_first_slots_from_pixels_start_where_the_first_frame_shows_the_objects():
    from lerobot_slotwm.nn.locate_objects import locate_objects

    model = pixel_located_savi()
    video = moving_squares_video(2, 3, 16)
    later_frame_changed = video.clone()
    later_frame_changed[:, 2] = 1.0
    with torch.no_grad():
        found = locate_objects(video[:, 0], model.background, num_blocks=2).positions
        # No positions given: the red, then the blue square (hue order) are where the first frame shows them.
        assert torch.allclose(found[:, :2], square_positions(video)[:, 0], atol=1e-5)
        state = model.initial_state(2, first_frame=video[:, 0])
        assert torch.equal(state.positions, found)
        out = model(video)  # training needs no positions either
        assert out["slots"].shape == (2, 3, 4, 16) and torch.isfinite(out["loss"])
        assert torch.allclose(out["slots"][:, 0], model.encode(later_frame_changed)[:, 0])
        moved = video.roll(4, dims=-1)  # the same scene 4 px to the right starts elsewhere
        assert not torch.allclose(model.encode(moved)[:, 0, :3], out["slots"][:, 0, :3], atol=1e-4)


def test_first_slots_from_pixels_need_the_frame_and_a_background():
    with pytest.raises(
        ValueError, match="This SAVi finds its first slots in the video's first frame: pass first_frame"
    ):
        pixel_located_savi().initial_state(1)
    with pytest.raises(ValueError, match="first_slots_from_pixels .* needs static_slot_background=True"):
        tiny_config(num_conditioned_slots=2, first_slots_from_pixels=True).validate()


def test_the_position_loss_of_a_savi_reading_pixels_only_trains_on_positions_found_in_every_frame():
    model = pixel_located_savi()
    model.config.position_loss_weight = 1.0
    model.position_readout = torch.nn.Linear(16, 2)
    video = moving_squares_video(2, 3, 16)
    positions, found = model.find_positions(video)
    # The squares, found in every frame by their first-frame hue; no pusher in these frames.
    assert torch.allclose(positions[:, :, :2], square_positions(video), atol=1e-5)
    assert found[:, :, :2].all() and not found[:, :, 2].any()
    out = model(video)  # no positions given
    tracked = out["tracked_positions"][:, :, :2]
    expected = (tracked - square_positions(video)).pow(2).mean(dim=(-2, -1))  # the unfound pusher does not count
    assert torch.allclose(out["tracking_error"], expected, atol=1e-6)
    assert set(out) >= {"position_error", "tracking_error"}
