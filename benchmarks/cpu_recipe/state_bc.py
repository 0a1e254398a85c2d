"""How much success can behaviour cloning get from our demos when it sees the true object locations?

A diagnostic for the CPU recipe, not part of the method: if an MLP on the simulator's exact object
locations (what the conditioned slots are trained to hold), the effector state and the instruction's
sentence embedding cannot reach the success target from N demos, no slot encoder or world model
trained on the same N demos will, and the lever is the number of demos, not the models.

    python benchmarks/cpu_recipe/state_bc.py --dataset outputs/recipe1/data/demos --episodes 100

Trains in memory (seconds), then runs the closed loop in `LanguageTableEnv` (block2block, 4 blocks,
seeds from --seed, success at 0.05) and prints the success rate.

`--goal` says how the MLP learns what to do: `instruction` (the default) is the sentence embedding;
`order` lists the pushed block first, the reference block second, then the other blocks and the
pusher (no sentence); `one-hot` keeps the blocks' fixed order and appends one-hot codes of the pushed
and the reference block. The last two tell how much of the gap is grounding the instruction in the
right blocks rather than pushing, and `one-hot` against `order` whether the ordering itself helps. The
demos do not record the goal: the env is reset with each demo's `episode_seed`, which gives its layout
and goal.

`--model instruction-attention` (with `--goal instruction`) tests an architecture for the gap between
the two: attention heads whose queries come from the sentence embedding pick objects out of
(location, identity) tokens, and the MLP sees what they picked beside its usual input.
"""

import argparse
import glob
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn
from tqdm import tqdm

from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder
from lerobot_slotwm.sim.env import LanguageTableEnv


def load_demos(root: Path):
    frames = pd.concat(pd.read_parquet(path) for path in sorted(glob.glob(str(root / "data/*/*.parquet"))))
    tasks = pd.read_parquet(root / "meta/tasks.parquet")
    task_of_index = {int(index): task for task, index in zip(tasks.index, tasks["task_index"], strict=True)}
    locations = np.stack([np.stack(row).reshape(-1) for row in frames["observation.object_locations"]])
    state = np.stack(frames["observation.state"].to_numpy())
    actions = np.stack(frames["action"].to_numpy())
    instructions = [task_of_index[int(index)] for index in frames["task_index"]]
    seeds = np.stack(frames["episode_seed"].to_numpy()).reshape(-1)
    return locations.astype(np.float32), state.astype(np.float32), actions.astype(np.float32), instructions, seeds


def goal_first_order(env: LanguageTableEnv, seeds: np.ndarray) -> np.ndarray:
    """Per frame, the object order (pushed, reference, other blocks, pusher) of its demo's goal."""
    order = None
    for seed in tqdm(np.unique(seeds), desc="goals", mininterval=10):
        env.reset(seed=int(seed))
        episode_order = env_object_order(env)
        if order is None:
            order = np.empty((len(seeds), len(episode_order)), dtype=np.int64)
        order[seeds == seed] = episode_order
    return order


def env_object_order(env: LanguageTableEnv) -> list[int]:
    names = list(env.object_positions())
    return object_order(names.index(env.goal.pushed), names.index(env.goal.reference), len(names))


def object_order(pushed: int, reference: int, num_blocks: int) -> list[int]:
    others = [index for index in range(num_blocks) if index not in (pushed, reference)]
    return [pushed, reference, *others, num_blocks]


def goal_inputs(goal: str, locations: np.ndarray, order: np.ndarray | None, embedding: np.ndarray | None):
    """(object locations, goal features) as the MLP sees them, one row per frame; `order` from goal_first_order."""
    if goal == "instruction":
        return locations, embedding
    if goal == "order":
        return reorder(locations, order), np.zeros((len(locations), 0), dtype=np.float32)
    blocks = np.eye(order.shape[1] - 1, dtype=np.float32)  # the last object is the pusher
    return locations, np.concatenate([blocks[order[:, 0]], blocks[order[:, 1]]], axis=1)


def reorder(locations: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Flattened (row, column) of each frame's objects in the given order."""
    objects = locations.reshape(len(locations), -1, 2)
    return np.take_along_axis(objects, order[:, :, None], axis=1).reshape(len(locations), -1)


class StatePolicy(nn.Module):
    def __init__(self, input_dim: int, hidden: int, action_dim: int = 2):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(input_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, action_dim),
        )

    def forward(self, x):
        return self.net(x)


class InstructionAttentionPolicy(nn.Module):
    """StatePolicy plus what the instruction picks: its queries read `heads` objects out of the objects' tokens.

    Input columns as main() builds them: the objects' (row, column) in their fixed order first, the sentence
    embedding last.
    """

    def __init__(self, input_dim: int, num_objects: int, text_dim: int, hidden: int, heads: int = 2, width: int = 64):
        super().__init__()
        self.num_objects, self.text_dim, self.heads, self.width = num_objects, text_dim, heads, width
        self.register_buffer("identity", torch.eye(num_objects))
        self.tokens = nn.Linear(2 + num_objects, width)
        self.queries = nn.Linear(text_dim, heads * width)
        self.mlp = StatePolicy(input_dim + heads * width, hidden)

    def forward(self, x):
        batch = len(x)
        objects = x[:, : 2 * self.num_objects].reshape(batch, self.num_objects, 2)
        tokens = self.tokens(torch.cat([objects, self.identity.expand(batch, -1, -1)], dim=-1))
        queries = self.queries(x[:, -self.text_dim :]).reshape(batch, self.heads, self.width)
        weights = torch.softmax(queries @ tokens.transpose(1, 2) / self.width**0.5, dim=-1)
        return self.mlp(torch.cat([x, (weights @ tokens).reshape(batch, -1)], dim=-1))


def fit(policy: nn.Module, x: torch.Tensor, y: torch.Tensor, rows: torch.Tensor, steps: int, desc: str) -> None:
    """Regress y on x over the given rows: AdamW 1e-3, cosine to 0, batches of 256."""
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-3, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    for _ in tqdm(range(steps), desc=desc, mininterval=10):
        batch = rows[torch.randint(0, len(rows), (256,))]
        loss = ((policy(x[batch]) - y[batch]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()


def report(result: dict, out: Path | None) -> None:
    print(json.dumps(result))
    if out is not None:
        with out.open("a") as file:
            file.write(json.dumps(result) + "\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--dataset", type=Path, required=True, help="a LeRobotDataset folder written by slotwm-data collect"
    )
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1000000)
    parser.add_argument("--no-state", action="store_true", help="leave the effector state out of the input")
    parser.add_argument(
        "--goal", choices=("instruction", "order", "one-hot"), default="instruction", help="see the top of this file"
    )
    parser.add_argument(
        "--model", choices=("mlp", "instruction-attention"), default="mlp", help="see the top of this file"
    )
    parser.add_argument("--out", type=Path, default=None, help="append a JSON line with the result here")
    args = parser.parse_args()
    if args.model == "instruction-attention" and args.goal != "instruction":
        parser.error(f"--model instruction-attention needs --goal instruction (its queries), got --goal {args.goal}")
    torch.manual_seed(0)

    locations, state, actions, instructions, seeds = load_demos(args.dataset)
    env = LanguageTableEnv(task="block2block", blocks="4", render_height=18, render_width=32)
    if args.goal == "instruction":
        text = FrozenTextEncoder("sentence-transformers/all-MiniLM-L6-v2")
        locations, goals = goal_inputs(args.goal, locations, None, text.encode(instructions).numpy())
    else:  # the goal comes from the env: no text encoder to load
        locations, goals = goal_inputs(args.goal, locations, goal_first_order(env, seeds), None)
    parts = [locations, goals] if args.no_state else [locations, state, goals]
    inputs = np.concatenate(parts, axis=1)
    mean, std = inputs.mean(0), inputs.std(0) + 1e-6
    action_mean, action_std = actions.mean(0), actions.std(0) + 1e-6
    x = torch.from_numpy((inputs - mean) / std)
    y = torch.from_numpy((actions - action_mean) / action_std)

    if args.model == "mlp":
        policy = StatePolicy(x.shape[1], args.hidden)
    else:
        policy = InstructionAttentionPolicy(x.shape[1], locations.shape[1] // 2, goals.shape[1], args.hidden)
    start = time.perf_counter()
    fit(policy, x, y, torch.arange(len(x)), args.steps, "train")
    train_s = time.perf_counter() - start
    with torch.no_grad():
        final_mse = float(((policy(x) - y) ** 2).mean())
    print(f"{len(x)} frames, train {train_s:.0f} s, final standardised action MSE {final_mse:.3f}")

    successes = 0
    policy.eval()
    for episode in tqdm(range(args.episodes), desc="eval", mininterval=5):
        observation, _ = env.reset(seed=args.seed + episode)
        order = np.array([env_object_order(env)])
        embedding = text.encode([env.task_description]).numpy() if args.goal == "instruction" else None
        for _ in range(200):
            object_locations, goal = goal_inputs(
                args.goal, observation["object_locations"].reshape(1, -1), order, embedding
            )
            features = [object_locations.reshape(-1), goal.reshape(-1)]
            if not args.no_state:
                features.insert(1, observation["agent_pos"])
            feature = (np.concatenate(features) - mean) / std
            with torch.no_grad():
                action = policy(torch.from_numpy(feature.astype(np.float32))[None])[0].numpy()
            observation, _, terminated, truncated, info = env.step(action * action_std + action_mean)
            if terminated or truncated:
                break
        successes += bool(info["is_success"])
    result = {
        "dataset": str(args.dataset),
        "frames": len(x),
        "steps": args.steps,
        "hidden": args.hidden,
        "no_state": args.no_state,
        "goal": args.goal,
        "model": args.model,
        "final_mse": round(final_mse, 4),
        "episodes": args.episodes,
        "seed": args.seed,
        "success": successes / args.episodes,
    }
    report(result, args.out)


if __name__ == "__main__":
    main()
