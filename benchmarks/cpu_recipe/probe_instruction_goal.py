"""Does the instruction's sentence embedding say which blocks the goal names? A linear probe per demo.

A diagnostic beside `state_bc.py`, whose MLP succeeds far less often with the instruction embedding
than with the goal's blocks given directly (`--goal one-hot` / `order`). If a logistic regression
reads the pushed and the reference block off the embedding of held-out instructions, the information
is there and what fails is the policy using it, not the text encoder.

    python benchmarks/cpu_recipe/probe_instruction_goal.py --dataset outputs/recipe2/data/demos_noise

One row per demo (its instruction and the goal its `episode_seed` resets the env to); the last 20 %
of demos are held out. Prints a JSON line per target.
"""

import argparse
from pathlib import Path

import numpy as np
from sklearn.linear_model import LogisticRegression
from state_bc import goal_first_order, load_demos, report

from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder
from lerobot_slotwm.sim.env import LanguageTableEnv


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--dataset", type=Path, required=True, help="a LeRobotDataset folder written by slotwm-data collect"
    )
    parser.add_argument("--out", type=Path, default=None, help="append the JSON lines here")
    args = parser.parse_args()

    _, _, _, frame_instructions, frame_seeds = load_demos(args.dataset)
    first_frames = np.sort(np.unique(frame_seeds, return_index=True)[1])  # one per demo, in the dataset's order
    instructions = [frame_instructions[frame] for frame in first_frames]
    seeds = frame_seeds[first_frames]

    env = LanguageTableEnv(task="block2block", blocks="4", render_height=18, render_width=32)
    order = goal_first_order(env, seeds)
    embeddings = FrozenTextEncoder("sentence-transformers/all-MiniLM-L6-v2").encode(instructions).numpy()
    split = int(0.8 * len(embeddings))
    num_blocks = order.shape[1] - 1
    targets = {"pushed": order[:, 0], "reference": order[:, 1], "pair": order[:, 0] * num_blocks + order[:, 1]}
    for name, target in targets.items():
        probe = LogisticRegression(max_iter=2000).fit(embeddings[:split], target[:split])
        result = {
            "dataset": str(args.dataset), "demos": len(instructions), "unique_instructions": len(set(instructions)),
            "target": name, "train_accuracy": round(probe.score(embeddings[:split], target[:split]), 3),
            "held_out_accuracy": round(probe.score(embeddings[split:], target[split:]), 3),
            "majority_class": round(np.bincount(target).max() / len(target), 3),
        }  # fmt: skip
        report(result, args.out)


if __name__ == "__main__":
    main()
