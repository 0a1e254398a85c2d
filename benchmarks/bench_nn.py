"""Seconds per training iteration (forward, and forward + backward) of the three models.

Run by hand, never by the tests:

    .venv/bin/python benchmarks/bench_nn.py                       # CPU, 2 threads, small and paper sizes
    .venv/bin/python benchmarks/bench_nn.py --device cuda --batch paper

"paper" sizes are the paper's (SAViConfig() etc.); "small" sizes are what a CPU can train. The
default batches are small so that the paper sizes finish on a CPU; `--batch paper` uses the
paper's training batches (SAVi 32 clips, world model 32, action decoder 16).
"""

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F  # noqa: N812

from lerobot_slotwm.nn import ActionDecoder, ActionDecoderConfig, LSlotFormer, SAVi, SAViConfig, WorldModelConfig

TEXT_DIM = 768  # T5-base
ACTION_DIM = 2

SIZES = {
    "paper": dict(savi=SAViConfig(), world_model=WorldModelConfig(), action_decoder=ActionDecoderConfig()),
    "small": dict(
        savi=SAViConfig(
            slot_dim=64,
            encoder_channels=32,
            encoder_strides=(2, 1, 1, 1),
            encoder_mlp_dim=64,
            slot_mlp_dim=128,
            init_mlp_dim=128,
            predictor_ff_dim=256,
            predictor_lstm_dim=128,
            decoder_channels=32,
        ),
        world_model=WorldModelConfig(d_model=128, num_layers=4, num_heads=4, ff_dim=512),
        action_decoder=ActionDecoderConfig(),
    ),
}
BATCHES = {
    "small": dict(savi=2, world_model=8, action_decoder=16),
    "paper": dict(savi=32, world_model=32, action_decoder=16),
}


def time_per_iteration(
    step: Callable[[], torch.Tensor], device: torch.device, iterations: int, backward: bool
) -> float:
    def run():
        loss = step()
        if backward:
            loss.backward()

    run()  # warm-up: allocations, cuDNN autotuning
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(iterations):
        run()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - start) / iterations


def benchmarks(size: str, batch: dict[str, int], device: torch.device):
    """(name, module, loss function, samples per iteration, sample unit) of each model at `size`."""
    configs = SIZES[size]
    savi_config, world_config, decoder_config = configs["savi"], configs["world_model"], configs["action_decoder"]
    slot_dim, num_slots = savi_config.slot_dim, savi_config.num_slots

    savi = SAVi(savi_config).to(device)
    video = torch.rand(batch["savi"], savi_config.clip_len, 3, savi_config.image_size, savi_config.image_size)
    video = (video * 2 - 1).to(device)
    yield "SAVi", savi, lambda: savi(video)["loss"], batch["savi"] * savi_config.clip_len, "frames"

    world_model = LSlotFormer(world_config, slot_dim, TEXT_DIM).to(device)
    history = torch.randn(batch["world_model"], world_config.history, num_slots, slot_dim, device=device)
    future = torch.randn(batch["world_model"], world_config.rollout, num_slots, slot_dim, device=device)
    text = torch.randn(batch["world_model"], TEXT_DIM, device=device)
    yield "LSlotFormer", world_model, lambda: world_model.loss(history, text, future), batch["world_model"], "windows"

    decoder = ActionDecoder(decoder_config, slot_dim, TEXT_DIM, ACTION_DIM, num_slots).to(device)
    slots = torch.randn(batch["action_decoder"], decoder_config.num_frames, num_slots, slot_dim, device=device)
    actions = torch.randn(batch["action_decoder"], ACTION_DIM, device=device)
    yield "ActionDecoder", decoder, lambda: F.mse_loss(decoder(slots), actions), batch["action_decoder"], "samples"


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", choices=sorted(SIZES), default=["small", "paper"])
    parser.add_argument("--batch", choices=sorted(BATCHES), default="small", help="batch sizes per model")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=3)
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    device = torch.device(args.device)
    print(f"torch {torch.__version__}, device={device}, threads={args.threads}, batch={args.batch}")
    print(f"{'size':6} {'model':14} {'params':>9} {'items':>6} {'fwd s/it':>9} {'fwd+bwd s/it':>13} {'per second':>16}")
    for size in args.sizes:
        for name, module, step, samples, unit in benchmarks(size, BATCHES[args.batch], device):
            parameters = sum(parameter.numel() for parameter in module.parameters())
            with torch.no_grad():
                forward = time_per_iteration(step, device, args.iterations, backward=False)
            training = time_per_iteration(step, device, args.iterations, backward=True)
            rate = f"{samples / training:.1f} {unit}"
            print(f"{size:6} {name:14} {parameters / 1e6:8.2f}M {samples:6} {forward:9.3f} {training:13.3f} {rate:>16}")


if __name__ == "__main__":
    main()
