"""Do SAVi's slots carry what the oracle's actions depend on? Held-out action MSE of one MLP on three inputs.

A diagnostic for the CPU recipe, beside `state_bc.py`: the same MLP, trained in memory on the frames of
a slot dataset (`slotwm-data extract-slots` output, which carries the object locations too), on
  locations  the simulator's exact object locations + effector state + instruction embedding,
  slots      the current frame's slots (flattened in slot order) + effector state + instruction,
  slots_only the slots + instruction (what the paper's 0-future decoder sees),
  state      effector state + instruction, no objects at all: what the others must beat,
  readout    (with --savi) the SAVi's own position read-out of each conditioned slot + effector state +
             instruction: the locations as the slots hold them,
  readout_blocks (with --savi) as readout, the blocks' slots only (the effector is in the state already),
  locations_noise_Npx (with --noise-pixels N ...) the exact locations with Gaussian noise of N pixels (at 64 x 64)
             added to each block coordinate of each frame: how precise a read-out must be,
scored on the last 10 % of episodes. If `slots` is as good as `locations`, the slots are not what holds
the action decoder back.

    python benchmarks/cpu_recipe/probe_slots_for_actions.py --dataset outputs/recipe2/data/slots \
        --savi outputs/recipe1/savi/checkpoints/last/pretrained_model
"""

import argparse
import glob
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from state_bc import StatePolicy, fit, report

from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True, help="a slot dataset written by extract-slots")
    parser.add_argument(
        "--savi", type=Path, default=None, help="the SAVi checkpoint that made the slots (adds 'readout')"
    )
    parser.add_argument("--inputs", nargs="+", default=None, help="only these inputs (default: all)")
    parser.add_argument(
        "--noise-pixels", type=float, nargs="+", default=[], help="add locations_noise_<N>px inputs for these N"
    )
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--hidden", type=int, default=512)
    parser.add_argument("--out", type=Path, default=None, help="append a JSON line with the results here")
    args = parser.parse_args()

    frames = pd.concat(pd.read_parquet(path) for path in sorted(glob.glob(str(args.dataset / "data/*/*.parquet"))))
    tasks = pd.read_parquet(args.dataset / "meta/tasks.parquet")
    task_of_index = {int(index): task for task, index in zip(tasks.index, tasks["task_index"], strict=True)}
    text = FrozenTextEncoder("sentence-transformers/all-MiniLM-L6-v2")
    instruction = text.encode([task_of_index[int(i)] for i in frames["task_index"]]).numpy()
    slots = np.stack([np.stack(row).reshape(-1) for row in frames["observation.slots"]]).astype(np.float32)
    locations = np.stack([np.stack(row).reshape(-1) for row in frames["observation.object_locations"]]).astype(
        np.float32
    )
    state = np.stack(frames["observation.state"].to_numpy()).astype(np.float32)
    actions = np.stack(frames["action"].to_numpy()).astype(np.float32)
    episodes = frames["episode_index"].to_numpy()
    held_out = episodes >= np.quantile(np.unique(episodes), 0.9)
    inputs = {
        "locations": np.concatenate([locations, state, instruction], axis=1),
        "slots": np.concatenate([slots, state, instruction], axis=1),
        "slots_only": np.concatenate([slots, instruction], axis=1),
        "state": np.concatenate([state, instruction], axis=1),
    }
    num_blocks = locations.shape[1] // 2 - 1  # the last location is the pusher's
    noise = np.random.default_rng(0).standard_normal((len(locations), 2 * num_blocks)).astype(np.float32)
    for pixels in args.noise_pixels:
        noisy = locations.copy()
        noisy[:, : 2 * num_blocks] += pixels / 64 * noise
        inputs[f"locations_noise_{pixels:g}px"] = np.concatenate([noisy, state, instruction], axis=1)
    if args.savi is not None:
        # Imported after reading the parquet files: it imports lerobot.datasets, whose pandas extension dtype
        # makes pd.concat of these array columns fail.
        from lerobot_slotwm.quality.checkpoints import load_savi_from, read_stage_checkpoint

        config, weights = read_stage_checkpoint(str(args.savi))
        savi = load_savi_from(config, weights, "cpu")
        per_slot = torch.from_numpy(slots.reshape(len(slots), config.savi.num_slots, config.savi.slot_dim))
        with torch.no_grad():
            readout = savi.read_locations(per_slot).reshape(len(slots), -1).numpy()
        read_out_abs_error = np.abs(readout - locations)
        read_out_error = float(read_out_abs_error.mean())
        blocks_error = float(read_out_abs_error[:, : 2 * num_blocks].mean())
        print(f"read-out vs true locations: mean abs error {read_out_error:.4f}, blocks only {blocks_error:.4f}")
        inputs["readout"] = np.concatenate([readout, state, instruction], axis=1)
        inputs["readout_blocks"] = np.concatenate([readout[:, : 2 * num_blocks], state, instruction], axis=1)
    action_mean, action_std = actions[~held_out].mean(0), actions[~held_out].std(0) + 1e-6
    y = torch.from_numpy((actions - action_mean) / action_std)
    results = {
        "dataset": str(args.dataset),
        "frames": len(y),
        "held_out_frames": int(held_out.sum()),
        "steps": args.steps,
    }
    if args.savi is not None:
        results["readout_abs_error"] = round(read_out_error, 4)
        results["readout_blocks_abs_error"] = round(blocks_error, 4)
    for name, features in inputs.items():
        if args.inputs is not None and name not in args.inputs:
            continue
        torch.manual_seed(0)
        mean, std = features[~held_out].mean(0), features[~held_out].std(0) + 1e-6
        x = torch.from_numpy((features - mean) / std)
        train = torch.from_numpy(np.flatnonzero(~held_out))
        policy = StatePolicy(x.shape[1], args.hidden)
        fit(policy, x, y, train, args.steps, name)
        with torch.no_grad():
            results[f"{name}_train_mse"] = round(float(((policy(x[~held_out]) - y[~held_out]) ** 2).mean()), 4)
            results[f"{name}_held_out_mse"] = round(float(((policy(x[held_out]) - y[held_out]) ** 2).mean()), 4)
        print(name, results[f"{name}_train_mse"], results[f"{name}_held_out_mse"])
    report(results, args.out)


if __name__ == "__main__":
    main()
