"""Why does a learned driver reward crash in dense traffic? Drive it and report, for every crash,
the last decision before it: the ego's target-speed index and speed, the leader's gap and speed in
its lane, and whether it hit the vehicle ahead (docs/highway_results.md quotes the output).

    OMP_NUM_THREADS=1 python scripts/diagnose_driver_crashes.py idm --episodes 6 --density 1.5
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("style")
    ap.add_argument("--seed", type=int, default=0, help="training seed of the run")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--density", type=float, default=1.5)
    ap.add_argument("--runs-dir", default=str(ROOT / "outputs" / "benchmarks"))
    ap.add_argument(
        "--target-speeds",
        nargs="+",
        type=float,
        default=None,
        help="m/s, the ego's target speeds (default: deep_irl.envs.demos.DRIVER_TARGET_SPEEDS, as the data)",
    )
    args = ap.parse_args(argv)

    from deep_irl.app.common import load_trained
    from deep_irl.envs.demos import EVAL_SEEDS_START, style_settings, target_speeds_of
    from deep_irl.envs.highway import DRIVER_FEATURE_NAMES, make_env
    from deep_irl.envs.policies import TTCPlanner
    from deep_irl.envs.traffic import lane_neighbours
    from deep_irl.eval.driving import reward_fn, run_episode

    names = list(DRIVER_FEATURE_NAMES)
    run = Path(args.runs_dir) / f"highway_drivers_{args.style}_s{args.seed}"
    model, _ = load_trained(run, len(names), feature_names=names)
    settings = (
        style_settings(args.density)
        if args.target_speeds is None
        else style_settings(args.density, target_speeds=args.target_speeds)
    )
    policy = TTCPlanner(reward_fn(model), settings)
    env = make_env(settings)
    out = []
    for k in range(args.episodes):
        last: dict = {}

        def hook(info: dict, last: dict = last) -> None:
            ego = info["env"].unwrapped.vehicle
            lead, lead_v, _, _, _ = lane_neighbours(info["env"], ego.lane_index)
            last.update(
                step=info["step"],
                action=info["action"],
                speed_index=int(ego.speed_index),
                speed=float(ego.speed),
                lead_gap=lead,
                lead_speed=lead_v,
            )

        rec = run_episode(policy, env, EVAL_SEEDS_START + k, on_step=hook)
        ego = env.unwrapped.vehicle
        hit = [v for v in env.unwrapped.road.vehicles if v is not ego and v.crashed]
        if rec["crashed"] and hit:
            ds = ego.lane.local_coordinates(hit[0].position)[0] - ego.lane.local_coordinates(ego.position)[0]
            last.update(hit_ahead=bool(ds > 0), hit_speed=float(hit[0].speed))
        last.update(seed=EVAL_SEEDS_START + k, crashed=rec["crashed"], length=rec["length"])
        out.append(last)
        print(json.dumps(last), flush=True)
    env.close()
    c = [o for o in out if o["crashed"]]
    speeds = list(target_speeds_of(settings.config))
    top = len(speeds) - 1
    print(
        f"{args.style} (target speeds {speeds}): {len(c)} of {len(out)} crashed; at the last decision before a "
        f"crash: at the lowest target speed {sum(o['speed_index'] == 0 for o in c)}, at the top one "
        f"{sum(o['speed_index'] == top for o in c)}, "
        f"at a target below 20 m/s {sum(speeds[o['speed_index']] < 20 for o in c)}, "
        f"leader slower than 20 m/s {sum(o['lead_gap'] is not None and o['lead_speed'] < 20 for o in c)}; "
        f"hit the vehicle ahead {sum(o.get('hit_ahead', False) for o in c)}"
    )


if __name__ == "__main__":
    main()
