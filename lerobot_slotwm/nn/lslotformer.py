"""LSlotFormer: the paper's language-guided world model in slot space.

SlotFormer (Wu et al. 2023) predicts the next frame's slots from the slots of the last T frames
with a transformer over all T*K slot tokens. The paper adds the instruction: its sentence
embedding (frozen T5-base, 768-d) is projected and given to a cross-attention in every layer, so
the predicted future follows the instruction instead of the scene's natural flow. With a single
context token the attention weights are all 1, so each layer's cross-attention adds the same learned
function of the instruction to every slot token: the words cannot pick the slot of the block they
name. `text_tokens` gives the cross-attention the encoder's token states instead (the paper's "T5
features" read as the encoder's output sequence), padding masked, so each slot token weighs the words.

Two choices keep the model equivariant to the order of the slots (slots have no fixed order):
positions are encoded over time only, the same for every slot of a frame, and attention is full
(not causal). Positions are numbered backwards, newest frame = 0, as in SlotFormer.
`slot_identity` gives that up on purpose, for slots that do have an order (see WorldModelConfig).
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn


@dataclass
class WorldModelConfig:
    """Sizes of LSlotFormer. The defaults are the paper's (SlotFormer's sizes for the rest)."""

    # Past frames of slots the model sees (T).
    history: int = 6
    # Frames rolled out during training and at inference (L).
    rollout: int = 10
    d_model: int = 256
    num_layers: int = 8
    num_heads: int = 8
    ff_dim: int = 1024
    dropout: float = 0.0
    # Add a learned embedding of each slot's index to its tokens. Off in the paper, whose slots have no
    # order. A conditioned SAVi gives slot i object i in the same order in every episode, and its slots
    # need not say in their content which object they hold; the index then tells the model which slot
    # is the block the instruction names.
    slot_identity: bool = False
    # Predict each slot's change from the newest frame instead of the slot itself. Off in the paper. Most slots
    # barely move from one frame to the next, so a model that starts as "copy the last slots" (its output layer
    # starts at zero) only has to learn the motion, where an absolute prediction must first relearn the slots.
    residual: bool = False
    # Cross-attend over the instruction's token states (B, L, Dt) with their padding mask instead of over its one
    # pooled vector (B, Dt), the paper's sentence embedding. Same weights either way; a model reads the text
    # the way it was trained to.
    text_tokens: bool = False
    # Training only, not in the paper, off by default: this fraction of the training windows has its history replaced
    # by its newest frame repeated, as the policy's history is at an episode's start. From a still history the
    # motion of the future can come only from the instruction, not from extrapolating the past.
    static_history_fraction: float = 0.0

    def validate(self) -> None:
        """The options' checks; SlotWMConfig.validate runs them too, where lerobot-train reports errors."""
        for name in ("history", "rollout", "d_model", "num_layers", "num_heads", "ff_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"WorldModelConfig.{name} must be at least 1, got {getattr(self, name)}")
        if self.d_model % self.num_heads != 0:
            raise ValueError(f"WorldModelConfig.d_model={self.d_model} must be divisible by num_heads={self.num_heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"WorldModelConfig.dropout must be in [0, 1), got {self.dropout}")
        if not 0.0 <= self.static_history_fraction <= 1.0:
            raise ValueError(
                f"WorldModelConfig.static_history_fraction must be in [0, 1], got {self.static_history_fraction}"
            )


def temporal_position_encoding(num_frames: int, dim: int, device=None) -> Tensor:
    """(num_frames, dim) sinusoidal encodings; the LAST frame gets position 0, the first num_frames-1."""
    positions = torch.arange(num_frames - 1, -1, -1, device=device, dtype=torch.float32)[:, None]
    frequencies = torch.exp(torch.arange(0, dim, 2, device=device, dtype=torch.float32) * (-math.log(10000.0) / dim))
    encoding = torch.zeros(num_frames, dim, device=device)
    encoding[:, 0::2] = torch.sin(positions * frequencies)
    encoding[:, 1::2] = torch.cos(positions * frequencies[: dim // 2])
    return encoding


def make_histories_static(history: Tensor, fraction: float, generator: torch.Generator | None = None) -> Tensor:
    """History windows (B, T, K, D) -> the same with a random `fraction` of them (each window with that probability)
    replaced by their newest frame repeated over T (WorldModelConfig.static_history_fraction)."""
    if fraction == 0:
        return history
    static = torch.rand(history.shape[0], generator=generator, device=history.device) < fraction
    return torch.where(static[:, None, None, None], history[:, -1:].expand_as(history), history)


def slot_loss(predicted: Tensor, target: Tensor) -> Tensor:
    """The paper's L_slot per frame: predicted and real slots (..., L, K, D) -> (..., L), each slot's squared L2
    distance averaged over the K slots. L_slot is its mean over the L rolled-out frames (and the batch)."""
    return (predicted - target).pow(2).sum(dim=-1).mean(dim=-1)


def _single_token_attention(attention: nn.MultiheadAttention, context: Tensor) -> Tensor:
    """`attention(q, context, context)` for a context of ONE token (B, 1, D), whatever the queries: the softmax over
    one key is 1, so the output is the projected value of that token, (B, 1, D), broadcast over the queries."""
    dim = attention.embed_dim
    value = nn.functional.linear(context, attention.in_proj_weight[2 * dim :], attention.in_proj_bias[2 * dim :])
    return attention.out_proj(value)


class LSlotFormer(nn.Module):
    """Slots of the last T frames + an instruction embedding (or its token states) -> the next frame's slots."""

    def __init__(self, config: WorldModelConfig, slot_dim: int, text_dim: int, num_slots: int | None = None):
        super().__init__()
        config.validate()  # not in the config's __post_init__: LeRobot's parser would hide its message
        if config.slot_identity and num_slots is None:
            raise ValueError("LSlotFormer with WorldModelConfig.slot_identity=True needs num_slots")
        self.config = config
        self.slot_dim = slot_dim
        self.text_dim = text_dim
        self.num_slots = num_slots
        self.slot_in = nn.Linear(slot_dim, config.d_model)
        if config.slot_identity:
            self.slot_embedding = nn.Parameter(torch.randn(num_slots, config.d_model) * 0.02)
        self.text_in = nn.Linear(text_dim, config.d_model)
        layer = nn.TransformerDecoderLayer(
            config.d_model,
            config.num_heads,
            config.ff_dim,
            dropout=config.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.transformer = nn.TransformerDecoder(layer, config.num_layers, norm=nn.LayerNorm(config.d_model))
        self.slot_out = nn.Linear(config.d_model, slot_dim)
        if config.residual:  # untrained, it predicts that nothing changes
            nn.init.zeros_(self.slot_out.weight)
            nn.init.zeros_(self.slot_out.bias)

    def forward(self, history: Tensor, text: Tensor, text_padding: Tensor | None = None) -> Tensor:
        """history (B, T, K, D), text (B, Dt) -> next slots (B, K, D). With config.text_tokens, text is the token
        states (B, L, Dt) and text_padding (B, L) bool is True at padded tokens (None: no padding)."""
        self._check_inputs(history, text, text_padding)
        return self._predict(history, self._cross_attention(text, text_padding))

    def rollout(
        self, history: Tensor, text: Tensor, steps: int | None = None, text_padding: Tensor | None = None
    ) -> Tensor:
        """Predict `steps` (default config.rollout) frames -> (B, steps, K, D) (text, text_padding: see forward).

        Each prediction is appended to the window and the oldest frame dropped, so the model runs
        on its own predictions, as at inference (SlotFormer found teacher forcing much worse).
        """
        steps = self.config.rollout if steps is None else steps
        if steps < 1:
            raise ValueError(f"LSlotFormer.rollout needs steps >= 1, got {steps}")
        self._check_inputs(history, text, text_padding)
        cross_attention = self._cross_attention(text, text_padding)  # the same instruction at every step
        window = history
        predictions = []
        for _ in range(steps):
            next_slots = self._predict(window, cross_attention)
            predictions.append(next_slots)
            window = torch.cat([window[:, 1:], next_slots[:, None]], dim=1)
        return torch.stack(predictions, dim=1)

    def _cross_attention(self, text: Tensor, text_padding: Tensor | None) -> list[Callable[[Tensor], Tensor]]:
        """Per layer, what its cross-attention block adds to the tokens x: attention over the projected instruction
        (its padding masked). A single context token (the pooled vector) has attention weight 1 for every query, so
        its block adds the same vector to every token: computed here once per layer and instruction, not per token
        and step (except where training's dropout would drop it differently each time)."""
        context = self.text_in(text) if self.config.text_tokens else self.text_in(text)[:, None, :]
        layers = self.transformer.layers
        if context.shape[1] == 1 and text_padding is None and not (self.training and self.config.dropout):
            added = [_single_token_attention(layer.multihead_attn, context) for layer in layers]
            return [lambda x, vector=vector: vector for vector in added]
        return [
            lambda x, layer=layer: layer._mha_block(layer.norm2(x), context, None, text_padding) for layer in layers
        ]

    def _predict(self, history: Tensor, cross_attention: list[Callable[[Tensor], Tensor]]) -> Tensor:
        """The next slots from checked inputs: `self.transformer`'s pre-norm decoder layers (then its norm) on the T*K
        slot tokens, computed only as far as the newest frame's K outputs need (they equal the full output's last K
        tokens): the last layer runs its queries and feed-forward on those K tokens alone. With the pooled instruction's
        cross-attention computed once, a rollout and a training step cost about 0.7x the full decoder's at
        configs/cpu/'s sizes (benchmarks/RESULTS.md)."""
        batch_size, num_frames, num_slots, _ = history.shape
        positions = temporal_position_encoding(num_frames, self.config.d_model, device=history.device)
        tokens = self.slot_in(history) + positions[None, :, None, :].to(history.dtype)
        if self.config.slot_identity:
            tokens = tokens + self.slot_embedding[None, None]
        x = tokens.reshape(batch_size, num_frames * num_slots, self.config.d_model)
        layers = self.transformer.layers
        for index, (layer, cross) in enumerate(zip(layers, cross_attention, strict=True)):
            normed = layer.norm1(x)
            queries = normed[:, -num_slots:] if index == len(layers) - 1 else normed
            attended = layer.self_attn(queries, normed, normed, need_weights=False)[0]
            x = x[:, -queries.shape[1] :] + layer.dropout1(attended)
            x = x + cross(x)
            x = x + layer._ff_block(layer.norm3(x))
        output = self.slot_out(self.transformer.norm(x))
        return history[:, -1] + output if self.config.residual else output

    def rollout_under(self, history: Tensor, instructions: list[str], encoder, steps: int | None = None) -> Tensor:
        """`rollout` under B instruction strings, read by `encoder` (a FrozenTextEncoder) the way this model was
        trained to: token states and padding mask with config.text_tokens, else the pooled embedding. The one place
        that picks, for every caller that rolls the model out under words."""
        if self.config.text_tokens:
            states, padding = encoder.encode_tokens(list(instructions))
            return self.rollout(history, states, steps, padding)
        return self.rollout(history, encoder.encode(list(instructions)), steps)

    def loss(self, history: Tensor, text: Tensor, future: Tensor, text_padding: Tensor | None = None) -> Tensor:
        """L_slot of a rollout over the L frames of `future` (B, L, K, D), the real frames' slots."""
        if future.ndim != 4 or future.shape[0] != history.shape[0] or future.shape[2:] != history.shape[2:]:
            raise ValueError(
                f"LSlotFormer.loss expects future as (B, L, K, D) matching history {tuple(history.shape)} "
                f"in B, K and D, got {tuple(future.shape)}"
            )
        return slot_loss(self.rollout(history, text, future.shape[1], text_padding), future).mean()

    def _check_inputs(self, history: Tensor, text: Tensor, text_padding: Tensor | None):
        if history.ndim != 4 or history.shape[-1] != self.slot_dim:
            raise ValueError(
                f"LSlotFormer expects history as (B, T, K, D={self.slot_dim}), got shape {tuple(history.shape)}"
            )
        if self.num_slots is not None and history.shape[2] != self.num_slots:
            raise ValueError(f"LSlotFormer was built for {self.num_slots} slots, got history with {history.shape[2]}")
        if history.shape[1] != self.config.history:
            raise ValueError(
                f"LSlotFormer was built for a history of {self.config.history} frames "
                f"(WorldModelConfig.history), got {history.shape[1]}"
            )
        batch_size = history.shape[0]
        if not self.config.text_tokens:
            if text.ndim != 2 or text.shape != (batch_size, self.text_dim):
                raise ValueError(
                    f"LSlotFormer expects text as (B={batch_size}, Dt={self.text_dim}), got shape {tuple(text.shape)}"
                    + (" (token states: those need WorldModelConfig.text_tokens=True)" if text.ndim == 3 else "")
                )
            if text_padding is not None:
                raise ValueError("LSlotFormer reads one pooled text vector (text_tokens=False), so no text_padding")
            return
        if text.ndim != 3 or text.shape[0] != batch_size or text.shape[2] != self.text_dim or text.shape[1] < 1:
            raise ValueError(
                f"LSlotFormer with WorldModelConfig.text_tokens=True expects text as token states "
                f"(B={batch_size}, L>=1, Dt={self.text_dim}), got shape {tuple(text.shape)}"
            )
        if text_padding is not None:
            if text_padding.dtype != torch.bool or text_padding.shape != text.shape[:2]:
                raise ValueError(
                    f"LSlotFormer expects text_padding as bool {tuple(text.shape[:2])} (True at padded tokens), got "
                    f"{text_padding.dtype} {tuple(text_padding.shape)}"
                )
