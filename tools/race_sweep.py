"""The race against the spread of the robots' sightings: model and simulator, both substrates.

Sweeps the per-robot sighting spread (the standard deviation of each robot's
delay from the object's appearance to its sighting) and draws, per substrate,

* the race model's probability that one object ends in two robots path
  finding at once (the checker's illegal meta-state), and that it ends with two
  path finders at all (:mod:`swarmrt.lab.race`, Monte-Carlo);
* the simulator's count of the first kind, each run's first object, with 95 %
  Wilson intervals, at a few points (the abstract environment, traced);
* the paper's regime: robots that "simultaneously detect an object", sightings within one
  camera frame of each other (shaded);
* the closed form's crossover (above it the physical substrate races more
  often) and the world's calibrated operating point (``profiles/world_env.yaml``): the
  sighting spreads the world measured, and the model's race there (stars).

    python tools/race_sweep.py --out docs/figures/race_sweep.png --seeds 100   # and .svg, .csv beside it
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarmrt.core.errors import SwarmError
from swarmrt.core.spec import load_spec
from swarmrt.lab.designs import PAPER_FLAWED
from swarmrt.lab.race import claim2_crossover_ms, episode_race_probability
from swarmrt.lab.race_check import measure, model_for, with_sighting
from swarmrt.lab.stats import wilson
from swarmrt.runtime.calibration import calibrated_env
from swarmrt.runtime.environment import EnvModel
from swarmrt.runtime.substrate import load_profile
from world.scene import WorldConfig

CAMERA_HZ = WorldConfig.camera_hz  # the world's camera: frames a second
COLOURS = {"simulation": "tab:blue", "physical": "tab:red"}


def sighting_mean(std_ms: float) -> float:
    """Keep the sighting delay nearly normal (cv <= 1/3), so the sweep moves the spread, not the shape."""
    return max(300.0, 3.0 * std_ms)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("docs/figures/race_sweep.png"))
    p.add_argument("--seeds", type=int, default=100, help="simulator runs per checked point")
    p.add_argument("--model-n", type=int, default=20000)
    args = p.parse_args()
    spec = load_spec(PAPER_FLAWED)
    grid = [0.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0]
    checked = [0.0, 30.0, 300.0, 3000.0]
    rows = []
    t0 = time.perf_counter()
    fig = Figure(figsize=(9.0, 6.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    xs = [max(g, 1.0) for g in grid]
    for sub in ("simulation", "physical"):
        profile = load_profile(sub, spec)
        instant, per_object = [], []
        for s in grid:
            model = model_for(spec, profile, with_sighting(EnvModel(), sighting_mean(s), s))
            hits, n = episode_race_probability(model, args.model_n)
            double, _ = episode_race_probability(model, args.model_n, per_object=True)
            instant.append(hits / n)
            per_object.append(double / n)
            rows.append(
                {
                    "substrate": sub,
                    "sighting_std_ms": s,
                    "source": "model",
                    "instant": hits / n,
                    "per_object": double / n,
                    "n": n,
                }
            )
        c = COLOURS[sub]
        ax.plot(xs, instant, "-", color=c, label=f"{sub}: model, two path finding at once")
        ax.plot(xs, per_object, ":", color=c, label=f"{sub}: model, two path finders for the object")
        for s in checked:
            env = with_sighting(EnvModel(), sighting_mean(s), s)
            duration = (sighting_mean(s) + 6 * s) / 1000.0 + 12.0
            got = measure(spec, profile, env, range(1, args.seeds + 1), duration, first_only=True)
            est, lo, hi = wilson(got.illegal, got.episodes)
            rows.append(
                {
                    "substrate": sub,
                    "sighting_std_ms": s,
                    "source": "simulator",
                    "instant": est,
                    "per_object": (got.illegal + got.near_miss) / max(1, got.episodes),
                    "n": got.episodes,
                }
            )
            if got.illegal:
                ax.errorbar([max(s, 1.0)], [est], yerr=[[est - lo], [hi - est]], fmt="o", color=c, capsize=3)
            else:  # none seen: the interval's upper end, as a bound
                ax.plot([max(s, 1.0)], [hi], "v", color=c)
    ax.plot([], [], "o", color="grey", label="simulator, first object, 95 % interval (v: none seen, upper end)")
    # The paper's regime: "if two or more robots simultaneously detect an object", i.e. sightings
    # within one camera frame of each other, with Table I's identification times doing the rest.
    frame_ms = 1000.0 / CAMERA_HZ
    ax.axvspan(0.8, frame_ms, color="gold", alpha=0.25, lw=0)
    ax.fill_between(
        [],
        [],
        [],
        color="gold",
        alpha=0.25,
        lw=0,
        label=f"the paper's regime: robots detect simultaneously (within a frame, {frame_ms:.0f} ms)",
    )
    x = claim2_crossover_ms(0.02, 31.16, 1390.8, 116.1)
    if x is not None:
        ax.axvline(
            x, color="grey", ls="--", lw=1, label=f"closed-form crossover ({x:.0f} ms): right of it physical races more"
        )
    try:
        envs = {sub: calibrated_env(sub) for sub in ("simulation", "physical")}
    except SwarmError as e:  # no calibration file: the figure is still worth drawing
        print(f"no calibrated operating point: {e}")
        envs = {}
    for sub, env in envs.items():
        sd = env.duration_ms("locate")[1]
        model = model_for(spec, load_profile(sub, spec), env)
        hits, n = episode_race_probability(model, args.model_n)
        ax.axvline(sd, color=COLOURS[sub], ls="-.", lw=1)
        ax.plot([sd], [hits / n], "*", color=COLOURS[sub], ms=11, mec="black", mew=0.5)
        rows.append(
            {
                "substrate": sub,
                "sighting_std_ms": sd,
                "source": "model, calibrated",
                "instant": hits / n,
                "per_object": episode_race_probability(model, args.model_n, per_object=True)[0] / n,
                "n": n,
            }
        )
    if envs:
        spreads = ", ".join(f"{sub} ± {e.duration_ms('locate')[1] / 1000:.1f} s" for sub, e in envs.items())
        ax.plot([], [], "-.", color="grey", lw=1, label=f"the world's sighting spread, calibrated ({spreads})")
        ax.plot(
            [], [], "*", color="grey", ms=11, mec="black", mew=0.5, label="model there, with the calibrated environment"
        )
    ax.set_xscale("log")
    ax.set_xlabel("spread of the robots' sightings (std of each robot's delay, ms; 0 drawn at 1)")
    ax.set_ylabel("share of objects")
    ax.set_yscale("log")
    ax.set_ylim(5e-4, 1.2)
    ax.set_title("The flawed design's race against the sighting spread (Table I timing)", fontsize=10)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.subplots_adjust(left=0.08, right=0.97, top=0.94, bottom=0.26)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    fig.savefig(args.out.with_suffix(".svg"))
    with args.out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {args.out} and {args.out.with_suffix('.csv')} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
