import pytest
import torch

from lerobot_slotwm.nn.lslotformer import (
    LSlotFormer,
    WorldModelConfig,
    make_histories_static,
    slot_loss,
    temporal_position_encoding,
)

SLOT_DIM, TEXT_DIM = 16, 8


def tiny_model(seed: int = 0, num_slots: int | None = None, **overrides) -> LSlotFormer:
    torch.manual_seed(seed)
    sizes = dict(history=3, rollout=4, d_model=32, num_layers=2, num_heads=4, ff_dim=64)
    sizes.update(overrides)
    return LSlotFormer(WorldModelConfig(**sizes), slot_dim=SLOT_DIM, text_dim=TEXT_DIM, num_slots=num_slots).eval()


def inputs(batch_size: int = 2, num_frames: int = 3, num_slots: int = 4, seed: int = 1):
    generator = torch.Generator().manual_seed(seed)
    history = torch.randn(batch_size, num_frames, num_slots, SLOT_DIM, generator=generator)
    text = torch.randn(batch_size, TEXT_DIM, generator=generator)
    return history, text


def test_shapes():
    model = tiny_model()
    history, text = inputs()
    assert model(history, text).shape == (2, 4, SLOT_DIM)
    assert model.rollout(history, text).shape == (2, 4, 4, SLOT_DIM)
    assert model.rollout(history, text, steps=2).shape == (2, 2, 4, SLOT_DIM)
    assert model.loss(history, text, torch.randn(2, 5, 4, SLOT_DIM)).ndim == 0


@pytest.mark.parametrize("text_tokens", [False, True])
@pytest.mark.parametrize("training", [False, True])
def test_prediction_equals_the_full_decoders_newest_frame(text_tokens, training):
    """The model computes only what the newest frame's outputs need (and one pooled token's cross-attention once):
    the result must be what torch's whole TransformerDecoder gives on all T*K tokens, in training and at inference."""
    model = tiny_model(residual=True, text_tokens=text_tokens, dropout=0.0).train(training)
    torch.nn.init.normal_(model.slot_out.weight)
    history, text = inputs()
    padding = None
    if text_tokens:
        text = torch.randn(2, 5, TEXT_DIM)
        padding = torch.tensor([[False, False, True, True, True], [False] * 5])
    tokens = model.slot_in(history) + temporal_position_encoding(3, 32)[None, :, None]
    context = model.text_in(text) if text_tokens else model.text_in(text)[:, None]
    decoded = model.transformer(tokens.reshape(2, 12, 32), context, memory_key_padding_mask=padding)
    expected = history[:, -1] + model.slot_out(decoded[:, -4:])
    assert torch.allclose(model(history, text, padding), expected, atol=1e-5)
    window = torch.cat([history[:, 1:], expected[:, None]], dim=1)
    second = model(window, text, padding)
    assert torch.allclose(model.rollout(history, text, 2, padding), torch.stack([expected, second], 1), atol=1e-5)


def test_positions_count_backwards_from_the_newest_frame():
    encoding = temporal_position_encoding(3, 8)
    position_zero = torch.tensor([0.0, 1.0] * 4)
    assert torch.allclose(encoding[-1], position_zero)
    assert not torch.allclose(encoding[0], position_zero)
    assert torch.allclose(temporal_position_encoding(5, 8)[-3:], encoding)


@pytest.mark.parametrize("residual", [False, True])
def test_equivariant_to_permuting_the_slots(residual):
    model = tiny_model(residual=residual)
    if residual:  # its output layer starts at zero: give it weights, or the test compares copies of the input
        torch.nn.init.normal_(model.slot_out.weight)
    history, text = inputs()
    permutation = torch.tensor([2, 0, 3, 1])
    with torch.no_grad():
        predicted = model(history, text)
        predicted_permuted = model(history[:, :, permutation], text)
    assert torch.allclose(predicted_permuted, predicted[:, permutation], atol=1e-5)


def test_slot_identity_makes_the_slot_order_matter():
    """With a learned embedding per slot index, permuting the slots is no longer just permuting the output."""
    model = tiny_model(num_slots=4, slot_identity=True)
    history, text = inputs()
    permutation = torch.tensor([2, 0, 3, 1])
    with torch.no_grad():
        predicted = model(history, text)
        predicted_permuted = model(history[:, :, permutation], text)
    assert not torch.allclose(predicted_permuted, predicted[:, permutation], atol=1e-4)
    with pytest.raises(ValueError, match="built for 4 slots, got history with 3"):
        model(history[:, :, :3], text)
    with pytest.raises(ValueError, match="slot_identity=True needs num_slots"):
        tiny_model(slot_identity=True)


def test_depends_on_frame_order():
    model = tiny_model()
    history, text = inputs()
    with torch.no_grad():
        assert not torch.allclose(model(history, text), model(history.flip(1), text), atol=1e-4)


def test_two_instructions_give_two_rollouts():
    model = tiny_model()
    history, text = inputs(batch_size=1)
    with torch.no_grad():
        first = model.rollout(history, text)
        second = model.rollout(history, torch.randn(1, TEXT_DIM))
    assert not torch.allclose(first, second, atol=1e-4)


def test_rollout_feeds_its_predictions_back():
    model = tiny_model()
    history, text = inputs()
    with torch.no_grad():
        rolled = model.rollout(history, text, steps=3)
        first = model(history, text)
        second = model(torch.cat([history[:, 1:], first[:, None]], dim=1), text)
        third = model(torch.cat([history[:, 2:], first[:, None], second[:, None]], dim=1), text)
    assert torch.allclose(rolled, torch.stack([first, second, third], dim=1), atol=1e-6)


def test_loss_is_the_papers_slot_loss():
    """L_slot = 1/L 1/K sum_t sum_k ||s_hat_tk - s_tk||^2: slot_loss gives it per frame, the model's loss its mean."""
    model = tiny_model()
    history, text = inputs()
    future = torch.randn(2, 2, 4, SLOT_DIM)
    with torch.no_grad():
        predicted = model.rollout(history, text, steps=2)
        per_frame = slot_loss(predicted, future)
        assert per_frame.shape == (2, 2)
        assert torch.allclose(per_frame[1, 0], (predicted[1, 0] - future[1, 0]).pow(2).sum() / 4)
        assert torch.allclose(model.loss(history, text, future), per_frame.mean())


def test_bad_inputs_are_clear_errors():
    model = tiny_model()
    history, text = inputs()
    with pytest.raises(ValueError, match=r"history of 3 frames \(WorldModelConfig.history\), got 5"):
        model(torch.randn(2, 5, 4, SLOT_DIM), text)
    with pytest.raises(ValueError, match=r"\(B, T, K, D=16\)"):
        model(torch.randn(2, 3, 4, 7), text)
    with pytest.raises(ValueError, match=r"text as \(B=2, Dt=8\)"):
        model(history, torch.randn(2, 9))
    with pytest.raises(ValueError, match="future as"):
        model.loss(history, text, torch.randn(2, 4, 3, SLOT_DIM))
    with pytest.raises(ValueError, match="divisible by num_heads"):
        WorldModelConfig(d_model=30, num_heads=4).validate()


def test_untrained_residual_model_copies_the_newest_slots():
    model = tiny_model(residual=True)
    history, text = inputs()
    with torch.no_grad():
        rolled = model.rollout(history, text, steps=3)
    assert torch.equal(rolled, history[:, -1:].expand(-1, 3, -1, -1))
    assert not torch.allclose(tiny_model()(history, text), history[:, -1], atol=1e-2)


@pytest.mark.parametrize("residual", [False, True])
def test_slot_loss_falls_when_overfitting_a_tiny_batch(residual):
    """Slots that move at a constant velocity: the future is a function of the history."""
    model = tiny_model(residual=residual).train()
    generator = torch.Generator().manual_seed(5)
    start, velocity = (
        torch.randn(2, 1, 4, SLOT_DIM, generator=generator),
        torch.randn(2, 1, 4, SLOT_DIM, generator=generator),
    )
    trajectory = start + 0.3 * velocity * torch.arange(7.0)[None, :, None, None]
    history, future = trajectory[:, :3], trajectory[:, 3:]
    text = torch.randn(2, TEXT_DIM, generator=generator)
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(40):
        loss = model.loss(history, text, future)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.3 * losses[0], losses


def token_inputs(batch_size: int = 2, num_tokens: int = 5, seed: int = 2):
    """Slots and token states, the last instruction two tokens shorter (padded)."""
    history, _ = inputs(batch_size, seed=seed)
    states = torch.randn(batch_size, num_tokens, TEXT_DIM, generator=torch.Generator().manual_seed(seed))
    padding = torch.zeros(batch_size, num_tokens, dtype=torch.bool)
    padding[-1, -2:] = True
    return history, states, padding


def test_token_states_shapes():
    model = tiny_model(text_tokens=True)
    history, states, padding = token_inputs()
    assert model(history, states, padding).shape == (2, 4, SLOT_DIM)
    assert model(history, states).shape == (2, 4, SLOT_DIM)  # no mask: every token is real
    assert model.rollout(history, states, 3, padding).shape == (2, 3, 4, SLOT_DIM)
    assert model.loss(history, states, torch.randn(2, 2, 4, SLOT_DIM), padding).ndim == 0


def test_padded_token_states_change_nothing():
    model = tiny_model(text_tokens=True)
    history, states, padding = token_inputs()
    changed = states.clone()
    changed[1, -2:] = 100.0 * torch.randn(2, TEXT_DIM)
    with torch.no_grad():
        rolled = model.rollout(history, states, 2, padding)
        assert torch.allclose(model.rollout(history, changed, 2, padding), rolled, atol=1e-6)
        # the same instruction alone, without its padding, rolls out the same
        assert torch.allclose(model.rollout(history[1:], states[1:, :-2], 2), rolled[1:], atol=1e-5)
        # a real token's state does count
        changed[1, 0] += 1.0
        assert not torch.allclose(model.rollout(history, changed, 2, padding)[1], rolled[1], atol=1e-4)


def test_token_attention_weighs_the_tokens_where_a_pooled_vector_cannot():
    """Cross-attention over one token (or over copies of one) is the same for every slot: its value. Over two
    different tokens it differs from the same over their mean, copied twice: the weights are not uniform."""
    model = tiny_model(text_tokens=True)
    history, states, _ = token_inputs(batch_size=1)
    pair = states[:, :2]
    mean = pair.mean(dim=1, keepdim=True)
    with torch.no_grad():
        over_mean = model(history, mean)
        assert torch.allclose(model(history, mean.expand(-1, 2, -1)), over_mean, atol=1e-5)
        assert torch.allclose(model(history, pair, torch.tensor([[False, True]])), model(history, pair[:, :1]))
        assert not torch.allclose(model(history, pair), over_mean, atol=1e-4)


def test_the_text_a_model_reads_is_checked_against_its_option():
    history, states, padding = token_inputs()
    pooled = tiny_model()
    with pytest.raises(ValueError, match="token states: those need WorldModelConfig.text_tokens=True"):
        pooled(history, states)
    with pytest.raises(ValueError, match="no text_padding"):
        pooled(history, states[:, 0], padding)
    tokens = tiny_model(text_tokens=True)
    with pytest.raises(ValueError, match=r"text_tokens=True expects text as token states \(B=2, L>=1, Dt=8\)"):
        tokens(history, states[:, 0])
    with pytest.raises(ValueError, match=r"text_padding as bool \(2, 5\)"):
        tokens(history, states, padding[:, :3])
    with pytest.raises(ValueError, match=r"text_padding as bool"):
        tokens(history, states, padding.float())


def test_slot_loss_falls_when_overfitting_a_tiny_batch_read_from_token_states():
    model = tiny_model(text_tokens=True).train()
    generator = torch.Generator().manual_seed(5)
    start, velocity = (torch.randn(2, 1, 4, SLOT_DIM, generator=generator) for _ in range(2))
    trajectory = start + 0.3 * velocity * torch.arange(7.0)[None, :, None, None]
    _, states, padding = token_inputs()
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(40):
        loss = model.loss(trajectory[:, :3], states, trajectory[:, 3:], padding)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.3 * losses[0], losses


@pytest.mark.parametrize("text_tokens", [False, True])
def test_rollout_under_instructions_reads_the_text_as_the_model_was_trained_to(tiny_t5, text_tokens):
    from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder

    encoder = FrozenTextEncoder(tiny_t5)
    torch.manual_seed(0)
    config = WorldModelConfig(history=3, rollout=2, d_model=32, num_layers=1, num_heads=4, ff_dim=64)
    config.text_tokens = text_tokens
    model = LSlotFormer(config, SLOT_DIM, encoder.dim).eval()
    history, _ = inputs()
    instructions = ["push the red moon", "push the blue cube to the left of the star"]
    with torch.no_grad():
        rolled = model.rollout_under(history, instructions, encoder)
        if text_tokens:
            states, padding = encoder.encode_tokens(instructions)
            assert padding.any()  # the shorter one is padded
            assert torch.equal(rolled, model.rollout(history, states, None, padding))
        else:
            assert torch.equal(rolled, model.rollout(history, encoder.encode(instructions)))


def test_static_histories_repeat_the_newest_frame_in_the_chosen_fraction_of_windows():
    history = torch.randn(400, 3, 2, 4)
    assert make_histories_static(history, 0.0) is history
    assert torch.equal(make_histories_static(history, 1.0), history[:, -1:].expand_as(history))
    mixed = make_histories_static(history, 0.25, torch.Generator().manual_seed(0))
    static = (mixed == history[:, -1:]).all(dim=(1, 2, 3))
    assert 0.15 < static.float().mean() < 0.35
    assert torch.equal(mixed[~static], history[~static])  # the others are untouched
    with pytest.raises(ValueError, match=r"static_history_fraction must be in \[0, 1\], got 1.5"):
        WorldModelConfig(static_history_fraction=1.5).validate()
