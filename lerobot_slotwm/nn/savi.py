"""SAVi: Slot Attention for Video (Kipf et al. 2022), the slot encoder of the paper.

Each camera frame is turned into K slot vectors, one per object (4 blocks, the arm and the
background in Language-Table). The slots of frame t start from a prediction made from the slots
of frame t-1, which is what keeps a slot bound to the same object over time. The model is trained
alone, first, by reconstructing every frame from its slots (no boxes, no optical flow).

Structure and sizes follow the paper's appendix and SlotFormer's SAVi, on which the paper builds:

    frame -> CNN (+ soft position embedding) -> LayerNorm -> MLP -> features (N pixels x 128)
    slots_{t-1} -> predictor (transformer over slots, LSTM cell) -> prior slots for frame t
    prior slots, features -> slot attention (2 iterations) -> slots_t
    slots_t -> spatial broadcast decoder, shared over slots -> RGB + mask per slot -> image

The parts live in slot_attention.py (slot attention, the initial slots, the predictor) and broadcast_decoder.py; this
module holds the encoder, the frame-by-frame recurrence, the configuration and the training loss.
Images are (B, 3, H, W) floats in [-1, 1] (pixels.py converts).

Options beyond the paper, all off by default: the conditional variant of SAVi (first slots made from the objects'
first-frame positions, given or found in the first frame's pixels), a position read-out loss, reconstruction losses
weighted towards coloured or foreground pixels, a decoder that draws at a lower resolution, position tracking (each
conditioned slot's attention is held near where its object was last seen) and static learned slots (which draw the
unchanging scene).
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from lerobot_slotwm.nn.broadcast_decoder import SoftPositionEmbedding, SpatialBroadcastDecoder
from lerobot_slotwm.nn.locate_objects import locate_objects
from lerobot_slotwm.nn.pixels import from_savi_range
from lerobot_slotwm.nn.slot_attention import SlotAttention, SlotInitialiser, SlotPredictor, keep_last_slots


@dataclass
class SAViConfig:
    """Sizes of SAVi. The defaults are the paper's sizes (6 slots of 128), at 64 x 64 frames; the paper's frames are
    128 x 128 (configs/paper/), and the encoder's strides and the decoder's grid follow from `image_size`."""

    num_slots: int = 6
    slot_dim: int = 128
    # Side of the square frames.
    image_size: int = 64
    encoder_channels: int = 64
    encoder_kernel_size: int = 5
    # One stride per 5x5 conv of the encoder. None applies the paper's rule: stride 2 in the first conv at 128 px and
    # above (its 128 px table), all 1 below (SlotFormer's 64 px setting). (2, 1, 1, 1) at 64 px is 4x cheaper.
    encoder_strides: tuple[int, ...] | None = None
    # Width of the per-pixel MLP after the CNN, which is also the slot attention input width.
    encoder_mlp_dim: int = 128
    num_iterations: int = 2
    # Hidden width of the residual MLP that follows the GRU in slot attention.
    slot_mlp_dim: int = 256
    # Hidden width of the MLP that turns the learnable initial latents into the first slots.
    init_mlp_dim: int = 256
    predictor_num_layers: int = 2
    predictor_num_heads: int = 4
    predictor_ff_dim: int = 512
    predictor_lstm: bool = True
    predictor_lstm_dim: int = 256
    # Side of the grid each slot is broadcast to. None applies the paper's rule: image_size / 8 (16 at 128 px).
    decoder_broadcast_size: int | None = None
    decoder_channels: int = 64
    decoder_kernel_size: int = 5
    # Side of the image the decoder draws; None: image_size. A smaller one is upsampled bilinearly (RGB and alpha
    # logits, before the softmax over slots) to image_size: the cheaper decoder. Decoding 64 px frames at 32 trained
    # 2.7x more frames/s on a CPU.
    decoder_resolution: int | None = None
    # Frames per training clip (the predictor's LSTM state is reset at each clip start).
    clip_len: int = 6
    # SAVi's conditional variant: the first this many slots of a video are made from the objects' (y, x) image
    # positions in its first frame, the others stay learned. 0 (the paper's setting) learns all initial slots.
    # Without it SAVi did not bind the blocks (under 1 % of a 64 x 64 frame) within a CPU budget.
    num_conditioned_slots: int = 0
    # Not in the paper, off by default. Weight of a loss asking a linear read-out of each conditioned slot for its
    # object's position in every frame, so that a slot learns to keep its object, not only to start on it.
    position_loss_weight: float = 0.0
    # Not in the paper, off by default. Per-pixel weight 1 + w * saturation of the target (max - min of RGB in
    # [0, 1]), normalised to mean 1 per frame: the coloured blocks count w/2 times more than the grey board.
    saturation_loss_weight: float = 0.0
    # Not in the paper, off by default. Each conditioned slot carries a position, its object's at the first frame and
    # then its attention's centroid after every slot-attention iteration, and its attention logits get a Gaussian
    # prior of width `tracking_width` (image fraction) around it, so a slot looks for its object where it last saw it
    # instead of drifting (the conditioned slots lost their blocks beyond the trained clip length). With
    # `position_loss_weight` the centroids are also trained towards the objects' positions.
    position_tracking: bool = False
    tracking_width: float = 0.08
    # Not in the paper, off by default. The learned slots (those not conditioned) keep their initial state in every
    # frame: neither the predictor nor slot attention changes them, though they still compete for pixels. Under a
    # fixed camera over a fixed scene (Language-Table's board and floor) such a slot can only draw the same image in
    # every frame, so whatever moves, the arm above all, must be drawn by the conditioned slots (without it the arm
    # was split between the pusher's slot and the background slot, which is what held FG-ARI down).
    static_learned_slots: bool = False
    # Not in the paper, off by default. With static_learned_slots and one learned slot: that slot's colours are a
    # given picture of the empty scene (the buffer `SAVi.background`, set by `set_background`) instead of its
    # decoder's; its mask is still learned. A learned static slot painted the forearm's colour where the arm is in
    # most frames; with the empty board's colours it pays for every arm pixel it takes, so the arm must go to a
    # conditioned slot.
    static_slot_background: bool = False
    # Not in the paper, off by default; needs static_slot_background. Adds w * d to the per-pixel loss weight, d the
    # target's largest RGB difference from the empty scene (in [0, 1]): whatever is not board or floor counts up to
    # w times more. The saturation weight counts the coloured blocks but hardly the white-and-grey arm, which is most
    # of FG-ARI's foreground.
    foreground_loss_weight: float = 0.0
    # Not in the paper, off by default; needs static_slot_background. The conditioned slots start where
    # `locate_objects` finds the blocks (num_conditioned_slots - 1 of them, in order of hue) and the pusher in the
    # video's first frame against the static slot's empty scene, not from given positions, and the position loss's
    # targets are found in every frame the same way: SAVi then reads pixels only, as on Google's recordings or a
    # real robot.
    first_slots_from_pixels: bool = False

    def validate(self) -> None:
        """The options' checks; SlotWMConfig.validate runs them too, where lerobot-train reports errors."""
        for name in ("num_slots", "slot_dim", "image_size", "num_iterations", "predictor_num_layers", "clip_len"):
            if getattr(self, name) < 1:
                raise ValueError(f"SAViConfig.{name} must be at least 1, got {getattr(self, name)}")
        if self.encoder_strides is not None and (len(self.encoder_strides) == 0 or min(self.encoder_strides) < 1):
            raise ValueError(
                f"SAViConfig.encoder_strides needs one stride >= 1 per conv layer, got {self.encoder_strides}"
            )
        for name in ("encoder_kernel_size", "decoder_kernel_size"):
            if getattr(self, name) % 2 == 0:
                raise ValueError(f"SAViConfig.{name} must be odd (for 'same' padding), got {getattr(self, name)}")
        stride_product = math.prod(self.resolved_encoder_strides)
        if self.image_size % stride_product != 0:
            raise ValueError(
                f"SAViConfig.image_size={self.image_size} is not divisible by the product of "
                f"encoder_strides={self.resolved_encoder_strides} ({stride_product})"
            )
        if not 1 <= self.resolved_decoder_resolution <= self.image_size:
            raise ValueError(
                f"SAViConfig.decoder_resolution must be between 1 and image_size={self.image_size}, "
                f"got {self.decoder_resolution}"
            )
        ratio = self.resolved_decoder_resolution / self.resolved_broadcast_size
        if ratio < 1 or ratio != 2 ** round(math.log2(ratio)):
            raise ValueError(
                f"SAViConfig decoder_resolution / decoder_broadcast_size must be a power of two (the decoder doubles "
                f"the grid until it is {self.resolved_decoder_resolution} px), got "
                f"{self.resolved_decoder_resolution} / {self.resolved_broadcast_size}"
            )
        if not 0 <= self.num_conditioned_slots <= self.num_slots:
            raise ValueError(
                f"SAViConfig.num_conditioned_slots must be between 0 and num_slots={self.num_slots}, "
                f"got {self.num_conditioned_slots}"
            )
        if self.position_loss_weight and not self.num_conditioned_slots:
            raise ValueError(
                "SAViConfig.position_loss_weight needs num_conditioned_slots > 0 (it reads the conditioned slots)"
            )
        if self.position_tracking and not self.num_conditioned_slots:
            raise ValueError(
                "SAViConfig.position_tracking needs num_conditioned_slots > 0 (it tracks the conditioned slots)"
            )
        if self.static_learned_slots and not 0 < self.num_conditioned_slots < self.num_slots:
            raise ValueError(
                f"SAViConfig.static_learned_slots needs conditioned slots and at least one learned slot: "
                f"num_conditioned_slots must be between 1 and num_slots - 1 = {self.num_slots - 1}, "
                f"got {self.num_conditioned_slots}"
            )
        if self.static_slot_background and not (
            self.static_learned_slots and self.num_slots - self.num_conditioned_slots == 1
        ):
            raise ValueError(
                "SAViConfig.static_slot_background needs static_learned_slots=True and exactly one learned slot "
                f"(num_conditioned_slots = num_slots - 1 = {self.num_slots - 1}), got static_learned_slots="
                f"{self.static_learned_slots}, num_conditioned_slots={self.num_conditioned_slots}"
            )
        if self.foreground_loss_weight and not self.static_slot_background:
            raise ValueError(
                "SAViConfig.foreground_loss_weight needs static_slot_background=True (it weighs each pixel by its "
                "difference from the static slot's empty scene)"
            )
        if self.first_slots_from_pixels:
            if not self.static_slot_background or self.num_conditioned_slots < 2:
                raise ValueError(
                    "SAViConfig.first_slots_from_pixels finds the blocks and the pusher against the static slot's "
                    "empty scene: it needs static_slot_background=True and num_conditioned_slots >= 2 (the blocks + "
                    f"the pusher), got static_slot_background={self.static_slot_background}, "
                    f"num_conditioned_slots={self.num_conditioned_slots}"
                )
        if self.tracking_width <= 0:
            raise ValueError(f"SAViConfig.tracking_width must be > 0, got {self.tracking_width}")
        if min(self.position_loss_weight, self.saturation_loss_weight, self.foreground_loss_weight) < 0:
            raise ValueError(
                "SAViConfig.position_loss_weight, saturation_loss_weight and foreground_loss_weight must be >= 0"
            )
        if self.slot_dim % self.predictor_num_heads != 0:
            raise ValueError(
                f"SAViConfig.slot_dim={self.slot_dim} must be divisible by "
                f"predictor_num_heads={self.predictor_num_heads}"
            )

    @property
    def resolved_encoder_strides(self) -> tuple[int, ...]:
        if self.encoder_strides is not None:
            return tuple(self.encoder_strides)
        first = 2 if self.image_size >= 128 else 1
        return (first, 1, 1, 1)

    @property
    def resolved_decoder_resolution(self) -> int:
        return self.image_size if self.decoder_resolution is None else self.decoder_resolution

    @property
    def resolved_broadcast_size(self) -> int:
        if self.decoder_broadcast_size is not None:
            return self.decoder_broadcast_size
        return max(1, self.image_size // 8)

    @property
    def feature_grid_size(self) -> int:
        """Side of the encoder's feature map: slot attention sees feature_grid_size**2 pixels."""
        return self.image_size // math.prod(self.resolved_encoder_strides)


@dataclass
class SAViState:
    """What SAVi carries from one frame to the next.

    `slots` are the last frame's slots, or the initial slots before the first frame (then
    `is_first` is True and the predictor is skipped). The LSTM tensors are (B*K, hidden), or None
    when the predictor has no LSTM. `positions` (B, num_conditioned_slots, 2) are the tracked (y, x)
    of the conditioned slots, None without position tracking.
    """

    slots: Tensor
    lstm_hidden: Tensor | None
    lstm_cell: Tensor | None
    is_first: bool
    positions: Tensor | None = None

    def first(self, count: int) -> "SAViState":
        """The state of the batch's first `count` videos: a batch of videos of different lengths, longest first,
        goes on without those that have ended instead of computing slots of padding frames."""
        rows = count * self.slots.shape[1]  # the LSTM's rows are video-major: (B*K, hidden)

        def keep(tensor: Tensor | None, n: int) -> Tensor | None:
            return None if tensor is None else tensor[:n]

        return SAViState(
            self.slots[:count], keep(self.lstm_hidden, rows), keep(self.lstm_cell, rows), self.is_first,
            keep(self.positions, count),
        )  # fmt: skip


class SAViEncoder(nn.Module):
    """Frame (B, 3, H, W) -> per-pixel features (B, N, encoder_mlp_dim)."""

    def __init__(self, config: SAViConfig):
        super().__init__()
        strides = config.resolved_encoder_strides
        layers = []
        in_channels = 3
        for index, stride in enumerate(strides):
            layers.append(
                nn.Conv2d(
                    in_channels,
                    config.encoder_channels,
                    config.encoder_kernel_size,
                    stride=stride,
                    padding=config.encoder_kernel_size // 2,
                )
            )
            # SlotFormer's code leaves out the last ReLU (the paper's table lists one): the position embedding is
            # added to that conv's output.
            if index < len(strides) - 1:
                layers.append(nn.ReLU())
            in_channels = config.encoder_channels
        self.cnn = nn.Sequential(*layers)
        self.position = SoftPositionEmbedding(config.encoder_channels, config.feature_grid_size)
        self.norm = nn.LayerNorm(config.encoder_channels)
        self.mlp = nn.Sequential(
            nn.Linear(config.encoder_channels, config.encoder_mlp_dim),
            nn.ReLU(),
            nn.Linear(config.encoder_mlp_dim, config.encoder_mlp_dim),
        )

    def forward(self, frames: Tensor) -> Tensor:
        features = self.cnn(frames).permute(0, 2, 3, 1)  # (B, h, w, C)
        features = self.position(features).flatten(1, 2)  # (B, N, C)
        return self.mlp(self.norm(features))


def saturation(images: Tensor) -> Tensor:
    """(..., 3, H, W) in [-1, 1] -> (..., 1, H, W): max - min over RGB in [0, 1], ~0 for grey, ~0.45 for a block."""
    rgb = from_savi_range(images)
    return rgb.amax(dim=-3, keepdim=True) - rgb.amin(dim=-3, keepdim=True)


def reconstruction_loss(reconstruction: Tensor, target: Tensor, pixel_weight: Tensor | None = None) -> Tensor:
    """SAVi's training loss, the paper's: the squared error of the reconstructed frames (..., 3, H, W), averaged per
    frame -> (...). `pixel_weight` (..., 1, H, W), an option beyond the paper, is normalised to mean 1 per frame, so
    it moves the loss between pixels without changing its scale."""
    squared_error = (reconstruction - target).pow(2)
    if pixel_weight is not None:
        squared_error = squared_error * (pixel_weight / pixel_weight.mean(dim=(-2, -1), keepdim=True))
    return squared_error.mean(dim=(-3, -2, -1))


def position_loss(estimate: Tensor, target: Tensor, found: Tensor | None = None) -> Tensor:
    """(..., P, 2) estimated and true (y, x) of P objects -> (...): the mean squared error per frame, over the objects
    `found` (..., P) only where given (0 for a frame without any)."""
    squared_error = (estimate - target).pow(2).mean(dim=-1)
    if found is None:
        return squared_error.mean(dim=-1)
    weight = found.to(squared_error.dtype)
    return (squared_error * weight).sum(dim=-1) / weight.sum(dim=-1).clamp(min=1)


class SAVi(nn.Module):
    """The slot encoder and its decoder. See the module docstring for the data flow."""

    def __init__(self, config: SAViConfig):
        super().__init__()
        config.validate()  # not in the config's __post_init__: LeRobot's parser would hide its message
        self.config = config
        num_learned = config.num_slots - config.num_conditioned_slots
        self.initial_slots = SlotInitialiser(
            num_learned, config.num_conditioned_slots, config.slot_dim, config.init_mlp_dim
        )
        if config.position_loss_weight:
            self.position_readout = nn.Linear(config.slot_dim, 2)
        self.encoder = SAViEncoder(config)
        self.slot_attention = SlotAttention(
            config.encoder_mlp_dim,
            config.slot_dim,
            config.slot_mlp_dim,
            config.num_iterations,
            tracking_grid_size=config.feature_grid_size if config.position_tracking else None,
            tracking_width=config.tracking_width,
            num_static=num_learned if config.static_learned_slots else 0,
        )
        self.predictor = SlotPredictor(
            config.slot_dim, config.predictor_num_layers, config.predictor_num_heads, config.predictor_ff_dim,
            config.predictor_lstm_dim if config.predictor_lstm else None,
        )  # fmt: skip
        self.decoder = SpatialBroadcastDecoder(
            config.slot_dim, config.resolved_broadcast_size, config.resolved_decoder_resolution, config.image_size,
            config.decoder_channels, config.decoder_kernel_size,
        )  # fmt: skip
        if config.static_slot_background:
            # Saved with the weights, so a checkpoint draws the picture it trained with.
            self.register_buffer("background", torch.zeros(3, config.image_size, config.image_size))

    def set_background(self, image: Tensor) -> None:
        """The empty scene (3, H, W) in [-1, 1] that the static slot draws (SAViConfig.static_slot_background)."""
        if not self.config.static_slot_background:
            raise ValueError("SAVi.set_background needs a SAVi built with SAViConfig.static_slot_background=True")
        size = self.config.image_size
        if tuple(image.shape) != (3, size, size):
            raise ValueError(f"SAVi.set_background needs a (3, {size}, {size}) image, got {tuple(image.shape)}")
        if image.min() < -1 or image.max() > 1:
            raise ValueError("SAVi.set_background needs an image in [-1, 1] (the frames' range)")
        self.background.copy_(image)

    def initial_state(
        self, batch_size: int, positions: Tensor | None = None, first_frame: Tensor | None = None
    ) -> SAViState:
        """The state before a video's first frame: initial slots, zeroed LSTM.

        A conditioned SAVi needs `positions` (B, num_conditioned_slots, 2), the objects' (y, x) in [0, 1] in the
        first frame: its first slots are made from them, the rest are learned. With first_slots_from_pixels it finds
        them in `first_frame` (B, 3, H, W) instead, unless given what `find_positions` found there. An unconditioned
        one ignores both.
        """
        if self.config.first_slots_from_pixels and positions is None:
            if first_frame is None:
                raise ValueError("This SAVi finds its first slots in the video's first frame: pass first_frame")
            self._check_images(first_frame, "first frame", expected_ndim=4)
            positions = locate_objects(first_frame, self.background, self.config.num_conditioned_slots - 1).positions
        elif self.config.num_conditioned_slots:
            self._check_positions(positions, batch_size, "positions", (self.config.num_conditioned_slots, 2))
        else:
            positions = None
        slots = self.initial_slots(batch_size, positions)
        lstm_hidden = lstm_cell = None
        if self.config.predictor_lstm:
            lstm_hidden = slots.new_zeros(batch_size * self.config.num_slots, self.config.predictor_lstm_dim)
            lstm_cell = torch.zeros_like(lstm_hidden)
        tracked = positions if self.config.position_tracking else None
        return SAViState(slots=slots, lstm_hidden=lstm_hidden, lstm_cell=lstm_cell, is_first=True, positions=tracked)

    def step(self, frame: Tensor, state: SAViState) -> tuple[Tensor, Tensor, SAViState]:
        """One frame (B, 3, H, W) -> slots (B, K, D), attention (B, K, N), next state.

        The predictor runs first (not before the first frame, which starts from the initial slots),
        then slot attention refines its prediction on the new frame.
        """
        self._check_images(frame, "frame", expected_ndim=4)
        slots, lstm_hidden, lstm_cell = state.slots, state.lstm_hidden, state.lstm_cell
        if not state.is_first:
            predicted, lstm_hidden, lstm_cell = self.predictor(slots, lstm_hidden, lstm_cell)
            if self.slot_attention.num_static:
                predicted = keep_last_slots(predicted, slots, self.slot_attention.num_static)
            slots = predicted
        slots, attention, positions = self.slot_attention(self.encoder(frame), slots, state.positions)
        return slots, attention, SAViState(slots, lstm_hidden, lstm_cell, is_first=False, positions=positions)

    def encode(self, video: Tensor, positions: Tensor | None = None) -> Tensor:
        """Video (B, T, 3, H, W) -> slots (B, T, K, D), frame after frame from a fresh state.

        `positions` (B, num_conditioned_slots, 2): a conditioned SAVi's first-frame object positions (unless it finds
        them in the first frame itself).
        """
        slots, _, _ = self._encode_with_attention(video, positions)
        return slots

    def decode(self, slots: Tensor) -> tuple[Tensor, Tensor]:
        """Slots (..., K, D) -> reconstruction (..., 3, H, W) and masks (..., K, 1, H, W).

        The masks are a softmax over slots, so every pixel's masks sum to 1.
        """
        *leading, num_slots, slot_dim = slots.shape
        decoded = self.decoder(slots.reshape(-1, slot_dim))
        decoded = decoded.reshape(*leading, num_slots, *decoded.shape[1:])
        rgb, alpha = decoded[..., :3, :, :], decoded[..., 3:, :, :]
        if self.config.static_slot_background:
            background = self.background.expand(*leading, 1, *self.background.shape)
            rgb = torch.cat([rgb[..., :-1, :, :, :], background], dim=-4)
        masks = alpha.softmax(dim=-4)
        reconstruction = (rgb * masks).sum(dim=-4)
        return reconstruction, masks

    def pixel_weight(self, video: Tensor) -> Tensor | None:
        """(..., 3, H, W) targets -> the reconstruction loss's per-pixel weight (..., 1, H, W), None for the paper's
        unweighted loss: 1 + saturation_loss_weight * saturation + foreground_loss_weight * difference from the
        empty scene."""
        config = self.config
        if not (config.saturation_loss_weight or config.foreground_loss_weight):
            return None
        weight = 1 + config.saturation_loss_weight * saturation(video)
        if config.foreground_loss_weight:
            difference = (video - self.background).abs().amax(dim=-3, keepdim=True) / 2
            weight = weight + config.foreground_loss_weight * difference
        return weight

    def forward(self, video: Tensor, positions: Tensor | None = None) -> dict[str, Tensor]:
        """Video (B, T, 3, H, W) in [-1, 1] -> slots, attention, reconstruction, masks and the losses.

        `positions` (B, T, num_conditioned_slots, 2): the objects' (y, x) in every frame; a conditioned SAVi starts from
        frame 0's (one with first_slots_from_pixels from its own finding, needing none), the position loss (if weighted)
        reads all. "recon_error" (B, T) is each frame's `reconstruction_loss`, "position_error" and "tracking_error"
        (with a position loss) the `position_loss` of the read-out and of the tracked centroids; "frame_loss" (B, T) is
        their weighted sum, the training loss of each frame, and "loss" its mean. With position tracking,
        "tracked_positions" (B, T, num_conditioned_slots, 2) are the slots' centroids.
        """
        config = self.config
        if config.num_conditioned_slots and not config.first_slots_from_pixels:
            self._check_positions(
                positions, video.shape[0], "positions", (video.shape[1], config.num_conditioned_slots, 2)
            )
        found = None
        if config.first_slots_from_pixels:  # found once: the first frame's start the slots, all are the loss's targets
            positions, found = self.find_positions(video) if config.position_loss_weight else (None, None)
        slots, attention, tracked = self._encode_with_attention(video, None if positions is None else positions[:, 0])
        reconstruction, masks = self.decode(slots)
        recon_error = reconstruction_loss(reconstruction, video, self.pixel_weight(video))
        frame_loss = recon_error
        out = {
            "slots": slots,
            "attention": attention,
            "recon": reconstruction,
            "masks": masks,
            "recon_error": recon_error,
        }
        if tracked is not None:
            out["tracked_positions"] = tracked
        if config.position_loss_weight:
            out["position_error"] = position_loss(self.read_locations(slots), positions, found)
            frame_loss = frame_loss + config.position_loss_weight * out["position_error"]
            if tracked is not None:
                out["tracking_error"] = position_loss(tracked, positions, found)
                frame_loss = frame_loss + config.position_loss_weight * out["tracking_error"]
        out["frame_loss"] = frame_loss
        out["loss"] = frame_loss.mean()
        return out

    @torch.no_grad()
    def find_positions(self, video: Tensor) -> tuple[Tensor, Tensor]:
        """Video (B, T, 3, H, W) -> where `locate_objects` finds the blocks and the pusher in every frame, (B, T,
        num_conditioned_slots, 2), and whether it found each (B, T, num_conditioned_slots): the first frame's blocks
        in order of hue, the later frames' matched to them by hue."""
        num_blocks = self.config.num_conditioned_slots - 1
        first = locate_objects(video[:, 0], self.background, num_blocks)
        located = [first] + [locate_objects(video[:, t], self.background, num_blocks, first.hues)
                             for t in range(1, video.shape[1])]  # fmt: skip
        positions = torch.stack([frame.positions for frame in located], dim=1).to(video.device)
        return positions, torch.stack([frame.found for frame in located], dim=1).to(video.device)

    def read_locations(self, slots: Tensor) -> Tensor:
        """Slots (..., K, D) -> where the conditioned slots say their objects are, (..., num_conditioned_slots, 2):
        the linear read-out the position loss trains (only a SAVi with position_loss_weight > 0 has one)."""
        if not self.config.position_loss_weight:
            raise ValueError("SAVi.read_locations needs a SAVi trained with SAViConfig.position_loss_weight > 0")
        return self.position_readout(slots[..., : self.config.num_conditioned_slots, :])

    def _encode_with_attention(self, video: Tensor, positions: Tensor | None) -> tuple[Tensor, Tensor, Tensor | None]:
        """-> slots (B, T, K, D), attention (B, T, K, N), tracked positions (B, T, P, 2) or None."""
        self._check_images(video, "video", expected_ndim=5)
        state = self.initial_state(video.shape[0], positions, video[:, 0])
        all_slots, all_attention, all_tracked = [], [], []
        for t in range(video.shape[1]):
            slots, attention, state = self.step(video[:, t], state)
            all_slots.append(slots)
            all_attention.append(attention)
            all_tracked.append(state.positions)
        tracked = None if state.positions is None else torch.stack(all_tracked, dim=1)
        return torch.stack(all_slots, dim=1), torch.stack(all_attention, dim=1), tracked

    def _check_positions(self, positions: Tensor | None, batch_size: int, name: str, shape: tuple[int, ...]):
        if positions is None:
            raise ValueError(
                f"This SAVi is conditioned (num_conditioned_slots={self.config.num_conditioned_slots}): its first "
                f"slots are made from the objects' positions, so {name} of shape (B, {', '.join(map(str, shape))}) "
                f"is required"
            )
        if tuple(positions.shape) != (batch_size, *shape):
            raise ValueError(
                f"SAVi expects {name} of shape (B={batch_size}, {', '.join(map(str, shape))}) as (y, x) in [0, 1], "
                f"got {tuple(positions.shape)}"
            )

    def _check_images(self, images: Tensor, name: str, expected_ndim: int):
        layout = "(B, 3, H, W)" if expected_ndim == 4 else "(B, T, 3, H, W)"
        if images.ndim != expected_ndim or images.shape[-3] != 3:
            raise ValueError(
                f"SAVi expects the {name} as {layout} RGB floats in [-1, 1], got shape {tuple(images.shape)}"
            )
        height, width = images.shape[-2:]
        size = self.config.image_size
        if (height, width) != (size, size):
            raise ValueError(
                f"SAVi was built for {size}x{size} images, got {height}x{width}; resize the frames to "
                f"{size}x{size} or build SAVi with image_size={height} (square frames only)"
            )
