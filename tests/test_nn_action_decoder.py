import pytest
import torch

from lerobot_slotwm.nn.action_decoder import (
    ActionDecoder,
    ActionDecoderConfig,
    behaviour_cloning_loss,
    self_only_attention_mask,
)

SLOT_DIM, TEXT_DIM, ACTION_DIM, NUM_SLOTS = 16, 8, 2, 3
TINY = dict(num_heads=4, ff_dim=32, mlp_hidden_dim=32, num_future=3)

# Every ablation of the paper's action decoder, at tiny sizes.
VARIANTS = {
    "default": dict(),
    "instruction_token": dict(use_instruction=True),
    "slot_group": dict(grouping="slot"),
    "slot_group_instruction": dict(grouping="slot", use_instruction=True),
    "mlp": dict(architecture="mlp"),
    "mlp_instruction": dict(architecture="mlp", use_instruction=True),
    "slot_mask": dict(slot_mask=True),
    "slot_mask_instruction": dict(slot_mask=True, use_instruction=True),
    "cross_attention_time": dict(architecture="cross_attention", use_instruction=True),
    "cross_attention_slot": dict(architecture="cross_attention", use_instruction=True, grouping="slot"),
    "cross_attention_8_layers": dict(architecture="cross_attention", use_instruction=True, num_layers=8),
    "past_frames": dict(num_past=2),
    "no_future": dict(num_future=0, use_instruction=True),
    "past_no_future": dict(num_past=2, num_future=0, use_instruction=True),
    "one_future": dict(num_future=1),
    "slot_identity": dict(slot_identity=True),
    "slot_group_identity": dict(grouping="slot", slot_identity=True),
    # Not in the paper: the instruction's queries pick slots for the head.
    "instruction_queries": dict(instruction_queries=2),
    "instruction_queries_slot_group": dict(grouping="slot", instruction_queries=2),
    "instruction_queries_mlp": dict(architecture="mlp", instruction_queries=2),
    "instruction_queries_no_future": dict(num_future=0, instruction_queries=1, slot_identity=True),
}


def build(seed: int = 0, **overrides) -> ActionDecoder:
    torch.manual_seed(seed)
    config = ActionDecoderConfig(**{**TINY, **overrides})
    return ActionDecoder(config, SLOT_DIM, TEXT_DIM, ACTION_DIM, num_slots=NUM_SLOTS)


def inputs(decoder: ActionDecoder, batch_size: int = 2, seed: int = 1):
    generator = torch.Generator().manual_seed(seed)
    slots = torch.randn(batch_size, decoder.config.num_frames, NUM_SLOTS, SLOT_DIM, generator=generator)
    text = torch.randn(batch_size, TEXT_DIM, generator=generator)
    return slots, text


@pytest.mark.parametrize("name", VARIANTS)
def test_every_variant_outputs_an_action_per_sample(name):
    decoder = build(**VARIANTS[name])
    slots, text = inputs(decoder)
    assert decoder(slots, text if decoder.config.reads_instruction else None).shape == (2, ACTION_DIM)


@pytest.mark.parametrize(
    "name",
    [
        "instruction_token", "slot_group_instruction", "mlp_instruction", "cross_attention_time",
        "instruction_queries", "instruction_queries_mlp",
    ],
)  # fmt: skip
def test_instruction_variants_use_the_instruction(name):
    decoder = build(**VARIANTS[name]).eval()
    slots, text = inputs(decoder)
    with torch.no_grad():
        assert not torch.allclose(decoder(slots, text), decoder(slots, text.flip(0)), atol=1e-5)


@pytest.mark.parametrize("name", ["default", "slot_group", "slot_mask", "cross_attention_slot", "instruction_queries"])
def test_transformer_variants_ignore_slot_order(name):
    decoder = build(**VARIANTS[name]).eval()
    slots, text = inputs(decoder)
    with torch.no_grad():
        action = decoder(slots, text if decoder.config.reads_instruction else None)
        permuted = decoder(slots[:, :, [2, 0, 1]], text if decoder.config.reads_instruction else None)
    assert torch.allclose(action, permuted, atol=1e-5)


@pytest.mark.parametrize("name", ["slot_identity", "slot_group_identity"])
def test_slot_identity_makes_the_slot_order_matter(name):
    decoder = build(**VARIANTS[name]).eval()
    slots, _ = inputs(decoder)
    with torch.no_grad():
        assert not torch.allclose(decoder(slots), decoder(slots[:, :, [2, 0, 1]]), atol=1e-4)


@pytest.mark.parametrize("name", ["default", "slot_group", "mlp"])
def test_frame_order_matters(name):
    decoder = build(**VARIANTS[name]).eval()
    slots, _ = inputs(decoder)
    with torch.no_grad():
        assert not torch.allclose(decoder(slots), decoder(slots.flip(1)), atol=1e-5)


def test_slot_mask_lets_only_the_action_token_see_everything():
    mask = self_only_attention_mask(4)
    allowed = ~mask
    assert allowed[-1].all()
    assert torch.equal(allowed[:-1], torch.eye(4, dtype=torch.bool)[:-1])

    masked = build(slot_mask=True).eval()
    unmasked = build(slot_mask=False).eval()
    unmasked.load_state_dict(masked.state_dict())
    slots, _ = inputs(masked)
    with torch.no_grad():
        assert not torch.allclose(masked(slots), unmasked(slots), atol=1e-5)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (dict(grouping="frame"), r"grouping='frame' is not known; valid values: \('time', 'slot'\)"),
        (dict(architecture="gru"), r"valid values: \('transformer', 'mlp', 'cross_attention'\)"),
        (dict(num_future=0), "num_future=0 .* set use_instruction=True"),
        (dict(architecture="cross_attention"), "set use_instruction=True"),
        (dict(architecture="mlp", grouping="slot"), "leave grouping='time'"),
        (dict(slot_mask=True, grouping="slot"), "slot_mask=True .* needs grouping='time'"),
        (dict(num_past=-1), "num_past must be >= 0"),
        (dict(instruction_queries=-1), "instruction_queries must be >= 0"),
        (dict(architecture="mlp", slot_identity=True), "mlp' flattens the slots in order"),
        (dict(num_future=0, use_instruction=True, rollout_from_current=True), "num_future=0 reads no rollout"),
    ],
)
def test_bad_config_is_a_clear_error(overrides, message):
    with pytest.raises(ValueError, match=message):
        ActionDecoderConfig(**overrides).validate()


def test_bad_inputs_are_clear_errors():
    decoder = build(use_instruction=True)
    slots, text = inputs(decoder)
    with pytest.raises(ValueError, match=r"\(B, F=4, K=3, D=16\) with F = num_past \(0\) \+ 1 \+ num_future \(3\)"):
        decoder(slots[:, :2], text)
    with pytest.raises(ValueError, match="K=3"):
        decoder(torch.randn(2, 4, 5, SLOT_DIM), text)
    with pytest.raises(ValueError, match="pass the instruction embedding"):
        decoder(slots, None)
    with pytest.raises(ValueError, match=r"text as \(B=2, Dt=8\)"):
        decoder(slots, torch.randn(2, 5))
    with pytest.raises(ValueError, match="divisible by ActionDecoderConfig.num_heads"):
        ActionDecoder(ActionDecoderConfig(num_heads=5), slot_dim=SLOT_DIM, text_dim=TEXT_DIM, action_dim=2)


def test_behaviour_cloning_loss_is_each_samples_mean_squared_action_error():
    predicted, target = torch.tensor([[1.0, 2.0], [0.0, 0.0]]), torch.tensor([[0.0, 0.0], [0.0, 3.0]])
    assert torch.equal(behaviour_cloning_loss(predicted, target), torch.tensor([2.5, 4.5]))


@pytest.mark.parametrize("name", ["default", "mlp"])
def test_behaviour_cloning_loss_falls_when_overfitting_a_tiny_batch(name):
    decoder = build(**VARIANTS[name])
    slots, _ = inputs(decoder, batch_size=8)
    actions = torch.randn(8, ACTION_DIM, generator=torch.Generator().manual_seed(3))
    optimizer = torch.optim.Adam(decoder.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = behaviour_cloning_loss(decoder(slots), actions).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0], losses


def selection_error(steps: int, **overrides) -> float:
    """Held-out MSE / variance on a selection task: the target is a slot's first two numbers, the instruction a
    one-hot of which slot (the slots have an order, as a conditioned SAVi's); new slots in every batch."""
    decoder = build(num_future=0, num_layers=1, slot_identity=True, **overrides)
    generator = torch.Generator().manual_seed(4)

    def task(batch_size):
        slots = torch.randn(batch_size, 1, NUM_SLOTS, SLOT_DIM, generator=generator)
        named = torch.randint(0, NUM_SLOTS, (batch_size,), generator=generator)
        text = torch.nn.functional.one_hot(named, TEXT_DIM).float()
        return slots, text, slots[torch.arange(batch_size), 0, named, :ACTION_DIM]

    optimizer = torch.optim.Adam(decoder.parameters(), lr=3e-3)
    for _ in range(steps):
        slots, text, target = task(64)
        loss = ((decoder(slots, text) - target) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    slots, text, target = task(512)
    with torch.no_grad():
        return float(((decoder.eval()(slots, text) - target) ** 2).mean() / target.var())


def test_instruction_queries_learn_to_read_the_slot_the_instruction_names():
    """What instruction_queries is for: the instruction token (the paper's option) leaves the selection to the
    transformer's attention and fits it far worse in the same steps."""
    queries, token = selection_error(600, instruction_queries=1), selection_error(600, use_instruction=True)
    assert queries < 0.1
    assert token > 3 * queries
