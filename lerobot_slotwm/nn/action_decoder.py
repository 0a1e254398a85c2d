"""The action decoder: an inverse-dynamics policy on slots, trained by behaviour cloning.

It sees the current frame's slots and the world model's predicted future slots (and optionally
some past frames and the instruction), and outputs the action that leads there:
a_T = pi(s_T, S_pred[, I]), trained with `behaviour_cloning_loss`. Input slots are (B, F, K, D) with
F = num_past + 1 + num_future frames in time order (past, current, future).

Default (the paper's): "time" grouping with a transformer. Each frame's K slots plus a learnable
action token form one sequence (no positional encoding, so slot order does not matter); the
transformer is shared over frames; the action tokens of all frames are concatenated in time order
and one Linear layer gives the action.

The paper's action-decoder ablations (and its appendix's slot mask) map to ActionDecoderConfig fields:

    variant                                   fields
    time group, transformer (default)         (defaults)
    + instruction token                       use_instruction=True
    slot group, transformer                   grouping="slot"
    slot group, + instruction                 grouping="slot", use_instruction=True
    time group, ResNet MLP                    architecture="mlp"
    MLP, + instruction                        architecture="mlp", use_instruction=True
    + slot mask                               slot_mask=True
    cross-attention to the instruction,       architecture="cross_attention", use_instruction=True,
      2 layers, time / slot group               grouping="time" / "slot"
    same, 8 layers                            ... num_layers=8
    + 5 past frames                           num_past=5
    0 / 1 / 5 / 10 / 20 future frames         num_future=0 (with use_instruction=True) / 1 / 5 / 10 / 20
    current + 5 past, no future               num_past=5, num_future=0, use_instruction=True

Not in the paper: `slot_identity=True` adds a learned embedding of each slot's index to its tokens, for
slots that have an order (a conditioned SAVi's; see WorldModelConfig.slot_identity). `instruction_queries=N`
lets the instruction pick slots: N queries made from the sentence embedding attend over each frame's slots, and
the N read-outs of every frame join the head's input. With the true object locations in place of slots, that
selection raised behaviour-cloning success from 27 % to 40 % in a CPU experiment. `rollout_from_current=True` has the
policy roll the world model out from the current slots alone (its history window filled with them), so that the
future it shows the decoder carries no past motion to copy.

Choices the paper leaves open, made here: the instruction token is a Linear projection of the
sentence embedding to the slot size; in "slot" grouping each slot's sequence runs over time, so it
gets a learned time embedding (without one the transformer could not tell past from future), and
the action tokens of the K slots are averaged (order-free, as the paper intends) before the Linear
head; the transformers are Pre-LN with a final LayerNorm.
"""

from dataclasses import dataclass

import torch
from torch import Tensor, nn

GROUPINGS = ("time", "slot")
ARCHITECTURES = ("transformer", "mlp", "cross_attention")


@dataclass
class ActionDecoderConfig:
    """Structure and sizes of the action decoder. The defaults are the paper's best variant."""

    # "time": each frame's K slots are one sequence; "slot": each slot's frames are one sequence.
    grouping: str = "time"
    # "transformer" (encoder), "mlp" (ResNet MLP over all slots flattened) or "cross_attention"
    # (transformer decoder whose cross-attention context is the instruction).
    architecture: str = "transformer"
    # Give the decoder the instruction embedding too: as one extra token ("transformer"), appended
    # to the flat input ("mlp"), or as the cross-attention context ("cross_attention", required).
    use_instruction: bool = False
    # Each slot token attends only to itself; the action token still attends to all.
    slot_mask: bool = False
    # Predicted future frames given to the decoder (0: current slots and instruction only).
    num_future: int = 10
    # Past frames of slots given to the decoder, before the current one.
    num_past: int = 0
    # The world model rolls out from the current frame's slots repeated over its history window (as at an episode's
    # first frame), not from the last frames: the rollout then holds no past motion for the decoder to copy. Not in
    # the paper; with the window, a 10-step decoder acted well only while the history moved. The policy reads this
    # field; the network does not.
    rollout_from_current: bool = False
    num_layers: int = 2
    num_heads: int = 8
    ff_dim: int = 128
    mlp_hidden_dim: int = 512
    mlp_num_blocks: int = 2
    # Learned embedding of each slot's index added to its tokens (not in the paper: its slots have no order).
    slot_identity: bool = False
    # Queries made from the instruction that read slots out of every frame for the head (0: off, the paper's).
    instruction_queries: int = 0

    def validate(self) -> None:
        """The options' checks; SlotWMConfig.validate runs them too, where lerobot-train reports errors."""
        if self.grouping not in GROUPINGS:
            raise ValueError(f"ActionDecoderConfig.grouping={self.grouping!r} is not known; valid values: {GROUPINGS}")
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"ActionDecoderConfig.architecture={self.architecture!r} is not known; valid values: {ARCHITECTURES}"
            )
        for name in ("num_future", "num_past", "instruction_queries"):
            if getattr(self, name) < 0:
                raise ValueError(f"ActionDecoderConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("num_layers", "num_heads", "ff_dim", "mlp_hidden_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"ActionDecoderConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.num_future == 0 and not self.reads_instruction:
            raise ValueError(
                "ActionDecoderConfig.num_future=0 leaves the decoder no way to know the task: "
                "set use_instruction=True (the paper's 'current slots + instruction' variant) or instruction_queries"
            )
        if self.rollout_from_current and self.num_future == 0:
            raise ValueError(
                "ActionDecoderConfig.rollout_from_current=True says where the world model's rollout starts, but "
                "num_future=0 reads no rollout: set num_future >= 1 or leave rollout_from_current=False"
            )
        if self.architecture == "cross_attention" and not self.use_instruction:
            raise ValueError(
                "ActionDecoderConfig.architecture='cross_attention' attends to the instruction: "
                "set use_instruction=True"
            )
        if self.architecture == "mlp" and self.grouping != "time":
            raise ValueError(
                "ActionDecoderConfig.architecture='mlp' flattens all frames and slots, so it has no grouping: "
                "leave grouping='time'"
            )
        if self.slot_identity and self.architecture == "mlp":
            raise ValueError(
                "ActionDecoderConfig.slot_identity=True: architecture='mlp' flattens the slots in order, so it "
                "already knows each slot's index; leave slot_identity=False"
            )
        if self.slot_mask and (self.architecture == "mlp" or self.grouping != "time"):
            raise ValueError(
                "ActionDecoderConfig.slot_mask=True masks attention between the slots of a frame: it needs "
                "grouping='time' and architecture 'transformer' or 'cross_attention'"
            )

    @property
    def num_frames(self) -> int:
        return self.num_past + 1 + self.num_future

    @property
    def reads_instruction(self) -> bool:
        """Whether forward() needs the instruction embedding."""
        return self.use_instruction or self.instruction_queries > 0


def behaviour_cloning_loss(predicted: Tensor, target: Tensor) -> Tensor:
    """The paper's action loss L_pi per sample: predicted and demonstrated actions (B, action_dim) -> (B,), the
    squared error averaged over the action's dimensions (the paper's ||a_hat - a||^2 divided by action_dim)."""
    return (predicted - target).pow(2).mean(dim=-1)


def self_only_attention_mask(num_tokens: int) -> Tensor:
    """(num_tokens, num_tokens) bool mask, True = blocked: every token sees only itself, except the
    last one (the action token), which sees all."""
    blocked = ~torch.eye(num_tokens, dtype=torch.bool)
    blocked[-1] = False
    return blocked


class ResNetMLP(nn.Module):
    """MLP with residual blocks (LayerNorm -> Linear -> ReLU -> Linear), as Language-Table's LAVA."""

    def __init__(self, input_dim: int, hidden_dim: int, num_blocks: int, output_dim: int):
        super().__init__()
        self.input = nn.Linear(input_dim, hidden_dim)
        self.blocks = nn.ModuleList(
            nn.Sequential(
                nn.LayerNorm(hidden_dim),
                nn.Linear(hidden_dim, hidden_dim),
                nn.ReLU(),
                nn.Linear(hidden_dim, hidden_dim),
            )
            for _ in range(num_blocks)
        )
        self.output = nn.Sequential(nn.LayerNorm(hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, output_dim))

    def forward(self, x: Tensor) -> Tensor:
        x = self.input(x)
        for block in self.blocks:
            x = x + block(x)
        return self.output(x)


class ActionDecoder(nn.Module):
    """Slots (B, num_past+1+num_future, K, D) [+ instruction (B, Dt)] -> action (B, action_dim)."""

    def __init__(self, config: ActionDecoderConfig, slot_dim: int, text_dim: int, action_dim: int, num_slots: int = 6):
        super().__init__()
        config.validate()  # not in the config's __post_init__: LeRobot's parser would hide its message
        if config.architecture != "mlp" and slot_dim % config.num_heads != 0:
            raise ValueError(
                f"ActionDecoder: slot_dim={slot_dim} must be divisible by "
                f"ActionDecoderConfig.num_heads={config.num_heads}"
            )
        self.config = config
        self.slot_dim = slot_dim
        self.text_dim = text_dim
        self.num_slots = num_slots
        read_out_dim = config.num_frames * config.instruction_queries * slot_dim
        if config.instruction_queries:
            self.queries = nn.Linear(text_dim, config.instruction_queries * slot_dim)
        if config.architecture == "mlp":
            input_dim = config.num_frames * num_slots * slot_dim + (text_dim if config.use_instruction else 0)
            self.mlp = ResNetMLP(input_dim + read_out_dim, config.mlp_hidden_dim, config.mlp_num_blocks, action_dim)
            return

        self.action_token = nn.Parameter(torch.randn(1, 1, slot_dim) * 0.02)
        if config.use_instruction:
            self.text_in = nn.Linear(text_dim, slot_dim)
        if config.grouping == "slot":
            self.time_embedding = nn.Parameter(torch.randn(config.num_frames, slot_dim) * 0.02)
        if config.slot_identity:
            self.slot_embedding = nn.Parameter(torch.randn(num_slots, slot_dim) * 0.02)
        layer_args = dict(dropout=0.0, batch_first=True, norm_first=True)
        if config.architecture == "transformer":
            layer = nn.TransformerEncoderLayer(slot_dim, config.num_heads, config.ff_dim, **layer_args)
            self.transformer = nn.TransformerEncoder(
                layer, config.num_layers, norm=nn.LayerNorm(slot_dim), enable_nested_tensor=False
            )
        else:
            layer = nn.TransformerDecoderLayer(slot_dim, config.num_heads, config.ff_dim, **layer_args)
            self.transformer = nn.TransformerDecoder(layer, config.num_layers, norm=nn.LayerNorm(slot_dim))
        attention_mask = None
        if config.slot_mask:
            has_text_token = config.use_instruction and config.architecture == "transformer"
            attention_mask = self_only_attention_mask(num_slots + int(has_text_token) + 1)
        self.register_buffer("attention_mask", attention_mask, persistent=False)
        head_input = config.num_frames * slot_dim if config.grouping == "time" else slot_dim
        self.head = nn.Linear(head_input + read_out_dim, action_dim)

    def forward(self, slots: Tensor, text: Tensor | None = None) -> Tensor:
        self._check_inputs(slots, text)
        if self.config.architecture == "mlp":
            features = [slots.flatten(1)]
            if self.config.instruction_queries:
                features.append(self._read_out(slots, text))
            if self.config.use_instruction:
                features.append(text)
            return self.mlp(torch.cat(features, dim=-1))

        batch_size, num_frames, num_slots, slot_dim = slots.shape
        if self.config.slot_identity:
            slots = slots + self.slot_embedding[None, None]
        read_outs = [self._read_out(slots, text)] if self.config.instruction_queries else []
        if self.config.grouping == "time":
            sequences = slots.reshape(batch_size * num_frames, num_slots, slot_dim)
        else:
            slots = slots + self.time_embedding[None, :, None, :]
            sequences = slots.transpose(1, 2).reshape(batch_size * num_slots, num_frames, slot_dim)
        groups_per_sample = sequences.shape[0] // batch_size

        instruction = None
        if self.config.use_instruction:
            instruction = self.text_in(text).repeat_interleave(groups_per_sample, dim=0)[:, None, :]
        tokens = [sequences]
        if instruction is not None and self.config.architecture == "transformer":
            tokens.append(instruction)
        tokens.append(self.action_token.expand(sequences.shape[0], -1, -1))
        tokens = torch.cat(tokens, dim=1)

        if self.config.architecture == "transformer":
            outputs = self.transformer(tokens, mask=self.attention_mask)
        else:
            outputs = self.transformer(tokens, instruction, tgt_mask=self.attention_mask)
        action_features = outputs[:, -1].reshape(batch_size, groups_per_sample, slot_dim)
        if self.config.grouping == "time":
            action_features = action_features.flatten(1)
        else:
            action_features = action_features.mean(dim=1)
        return self.head(torch.cat([action_features, *read_outs], dim=-1))

    def _read_out(self, slots: Tensor, text: Tensor) -> Tensor:
        """(B, F, K, D) slots -> (B, F * instruction_queries * D): each query's softmax-weighted slot, per frame."""
        batch_size, num_frames, _, slot_dim = slots.shape
        queries = self.queries(text).reshape(batch_size, 1, self.config.instruction_queries, slot_dim)
        weights = torch.softmax(queries @ slots.transpose(2, 3) / slot_dim**0.5, dim=-1)  # (B, F, queries, K)
        return (weights @ slots).reshape(batch_size, -1)

    def _check_inputs(self, slots: Tensor, text: Tensor | None):
        expected = (self.config.num_frames, self.num_slots, self.slot_dim)
        if slots.ndim != 4 or tuple(slots.shape[1:]) != expected:
            raise ValueError(
                f"ActionDecoder expects slots as (B, F={expected[0]}, K={expected[1]}, D={expected[2]}) with "
                f"F = num_past ({self.config.num_past}) + 1 + num_future ({self.config.num_future}), "
                f"got shape {tuple(slots.shape)}"
            )
        if not self.config.reads_instruction:
            return
        if text is None:
            raise ValueError(
                "ActionDecoder was built with use_instruction=True or instruction_queries > 0: pass the instruction "
                "embedding (B, Dt)"
            )
        if text.shape != (slots.shape[0], self.text_dim):
            raise ValueError(
                f"ActionDecoder expects text as (B={slots.shape[0]}, Dt={self.text_dim}), got shape {tuple(text.shape)}"
            )
