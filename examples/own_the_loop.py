"""Own the loop: step the room scene by hand and watch the packed zone.

    python examples/own_the_loop.py [--cell 0.1] [--t-end 20]

Prints, every simulated second, the persons inside, the evacuated, the
packed area and the length of the packed zone's boundary.
"""

import argparse
from pathlib import Path

import crowdfv

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--cell", type=float, default=None, help="grid spacing (m); default the scene's")
parser.add_argument("--t-end", type=float, default=20.0, help="simulated seconds")
args = parser.parse_args()

overrides = [f"run.t_end={args.t_end}"] + ([f"domain.cell={args.cell}"] if args.cell else [])
scene = crowdfv.load_scene(Path(__file__).with_name("room.toml"), overrides=overrides)
sim = crowdfv.Simulation(scene)

print(f"{'t (s)':>6} {'inside':>8} {'evacuated':>10} {'packed m2':>10} {'front m':>8}")
next_print = 0.0
while sim.t < scene.run.t_end - 1e-9:
    if sim.t >= next_print - 1e-9:
        length, _ = sim.fronts().summary("packed")
        print(f"{sim.t:6.1f} {sim.inside:8.2f} {sim.evacuated:10.2f} {sim.congested_area:10.2f} {length:8.2f}")
        next_print += 1.0
    sim.step(dt=next_print - sim.t)  # never step past the next print time
print(f"mass error {abs(sim.inside + sim.evacuated - sim.initial_mass) / sim.initial_mass:.1e}")
