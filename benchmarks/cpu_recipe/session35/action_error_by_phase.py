"""Session 35: benchmarks/on_policy_action_error.py's steps, split by episode outcome and by step index.

    python benchmarks/cpu_recipe/session35/action_error_by_phase.py outputs/ope35/*.json

Pooled numbers are dominated by the long failed episodes (200 steps each); this prints, per policy and driver, the
RMS error, the policy's and the oracle's RMS action and the direction cosine over steps 0-9, 10-29, 30-199 of the
successful and of the failed episodes; then the RMS error / the policy's RMS action at steps 0, 1, 2, 4 and 8 of
every episode (step 0's state is the same for both drivers: the same seed).
"""

import json
import sys

import numpy as np

PHASES = ((0, 10), (10, 30), (30, 200))
STEP_INDICES = (0, 1, 2, 4, 8)
MOVING = 1e-3  # metres: the direction cosine counts steps where both actions are longer


def episodes(steps: np.lib.npyio.NpzFile, driver: str) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    policy, oracle = steps[f"{driver}_policy_actions"], steps[f"{driver}_oracle_actions"]
    bounds = [*steps[f"{driver}_episode_starts"], len(policy)]
    return [
        (policy[start:end], oracle[start:end], bool(success))
        for start, end, success in zip(bounds[:-1], bounds[1:], steps[f"{driver}_success"], strict=True)
    ]


def row(pairs: list[tuple[np.ndarray, np.ndarray]]) -> str:
    if not pairs:
        return "no steps"
    policy = np.concatenate([p for p, _ in pairs])
    oracle = np.concatenate([o for _, o in pairs])
    if not len(policy):
        return "no steps"
    norms = np.linalg.norm(policy, axis=1) * np.linalg.norm(oracle, axis=1)
    moving = norms > MOVING**2
    cosine = ((policy * oracle).sum(axis=1)[moving] / norms[moving]).mean() if moving.any() else float("nan")
    rms = lambda a: 1000 * np.sqrt(np.mean(a**2))  # noqa: E731
    return (
        f"{len(policy):6d} steps  error {rms(policy - oracle):5.1f} mm  policy {rms(policy):5.1f}  "
        f"oracle {rms(oracle):5.1f}  cosine {cosine:6.3f}"
    )


for path in sys.argv[1:]:
    for result in json.load(open(path)):
        steps = np.load(result["steps_file"])
        print(result["steps_file"])
        for driver in ("oracle", "policy"):
            runs = episodes(steps, driver)
            print(f"  {driver} drives: success {np.mean([s for *_, s in runs]):.2f} of {len(runs)}")
            for outcome in (True, False):
                chosen = [(p, o) for p, o, s in runs if s == outcome]
                for low, high in PHASES:
                    label = f"{'succeeded' if outcome else 'failed':9s} ({len(chosen):3d}) steps {low}-{high - 1}"
                    print(f"    {label:34s} {row([(p[low:high], o[low:high]) for p, o in chosen])}")
        for driver in ("oracle", "policy"):
            runs = episodes(steps, driver)
            cells = []
            for index in STEP_INDICES:
                at = [(p[index], o[index]) for p, o, _ in runs if len(p) > index]
                policy, oracle = np.array([p for p, _ in at]), np.array([o for _, o in at])
                error, size = 1000 * np.sqrt(np.mean((policy - oracle) ** 2)), 1000 * np.sqrt(np.mean(policy**2))
                cells.append(f"step {index}: {error:4.1f} / {size:4.1f}")
            print(f"  {driver} drives, error / policy's action (mm): " + "  ".join(cells))
