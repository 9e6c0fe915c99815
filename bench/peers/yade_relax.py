# The YADE peer of `lagrain work-precision`: run by YADE's own command line,
#   yade -n -x -j1 bench/peers/yade_relax.py RUN_DIR OUT [thresholds] [move_iterations] [damping] [max_seconds]
# on the packing, bonds and prescribed motion of a lagrain run folder's model/ (grains, pairs, constraints;
# docs/guide.md "The run folder"): spheres of the grains' radii in the plane z = 0, 2-D motion (z and the
# out-of-plane rotations blocked), a cohesive bond per pair of pairs.csv (CohFrictMat,
# Ip2_CohFrictMat_CohFrictMat_CohFrictPhys, Law2_ScGeom6D_CohFrictPhys_CohesionMoment with the moment law,
# cohesion never broken, no friction sliding). Each bond's stiffnesses are set to the pair's constants:
# kn = a (stretch), ks = c (slide), kr = b (bend); twist is blocked by the 2-D motion.
# The prescribed components move at constant velocity to their value at lambda = 1 over move_iterations
# time steps and are then held; NewtonIntegrator's damping then takes the dynamics to rest. At each
# threshold of YADE's unbalancedForce() (1e-2 ... 1e-6 unless given) the state is written, in one run.
# Limits of the mapping: YADE's shear and bending are incremental (summed from relative velocities over the
# steps, the shear rotated with the contact), lagrain's are exact functions of the state; YADE's normal is the
# overlap of the spheres along the centre line, lagrain's dl subtracts r cos(beta) of both grains; at small
# rotations both agree to first order. Loads (model/loads.csv) are not supported: the script stops.
# Writes OUT/yade.csv (threshold,epoch,iterations,unbalanced,time_step) and OUT/states/threshold-K.csv
# (grain,x,y,rotation, 17 significant digits). The epoch is time.time() when the threshold was reached.
import math
import os
import sys
import time

from yade import O, utils
from yade.wrapper import (CohFrictMat, Sphere, ForceResetter, InsertionSortCollider, Bo1_Sphere_Aabb,
                          InteractionLoop, Ig2_Sphere_Sphere_ScGeom6D, Ip2_CohFrictMat_CohFrictMat_CohFrictPhys,
                          Law2_ScGeom6D_CohFrictPhys_CohesionMoment, NewtonIntegrator)


def rows(path):
    with open(path) as fh:
        return [line.strip().split(",") for line in fh if line.strip()][1:]


args = [a for a in sys.argv[1:] if not a.endswith(".py")]
run_dir, out = args[0], args[1]
thresholds = [float(v) for v in (args[2] if len(args) > 2 else "1e-2,1e-3,1e-4,1e-5,1e-6").split(",")]
move_iterations = int(args[3]) if len(args) > 3 else 200
damping = float(args[4]) if len(args) > 4 else 0.4
max_seconds = float(args[5]) if len(args) > 5 else 600.0
model = os.path.join(run_dir, "model")
if rows(os.path.join(model, "loads.csv")):
    sys.exit("yade_relax: loads are not supported, only prescribed motion")

grains = [(float(r[1]), float(r[2]), float(r[3])) for r in rows(os.path.join(model, "grains.csv"))]
pairs = [(int(r[1]), int(r[2]), float(r[3]), float(r[4]), float(r[5])) for r in rows(os.path.join(model, "pairs.csv"))]
ubar = {}
for g, comp, value in (r[:3] for r in rows(os.path.join(model, "constraints.csv"))):
    ubar.setdefault(int(g), {})[comp] = float(value)

rmin = min(r for _, _, r in grains)
# Unit mass for the smallest grain; huge cohesion and friction: the bonds stay elastic.
mat = O.materials.append(CohFrictMat(young=1.0, poisson=1.0, density=1.0 / (4.0 / 3.0 * math.pi * rmin**3),
                                     frictionAngle=math.atan(1e6), isCohesive=True, normalCohesion=1e30,
                                     shearCohesion=1e30, momentRotationLaw=True, label="bonded"))
ids = [O.bodies.append(utils.sphere((x, y, 0), r, material=mat)) for x, y, r in grains]
letter = {"x": "x", "y": "y", "rotation": "Z"}
for g, comps in ubar.items():
    b = O.bodies[ids[g]]
    # Fully prescribed grains are not dynamic: they move with their velocity and unbalancedForce() leaves
    # their reactions out (a partly prescribed grain's reaction would count as unbalanced force).
    if len(comps) == 3:
        b.dynamic = False
    else:
        b.state.blockedDOFs = "zXY" + "".join(letter[c] for c in comps)
for g in range(len(grains)):
    if g not in ubar:
        O.bodies[ids[g]].state.blockedDOFs = "zXY"

ip2 = Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True, setCohesionOnNewContacts=False)
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb()]),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D()], [ip2],
                    [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, always_use_moment_law=True)]),
    NewtonIntegrator(damping=damping, gravity=(0, 0, 0)),
]
for i, j, a, b, c in pairs:
    inter = utils.createInteraction(ids[i], ids[j])
    inter.phys.kn, inter.phys.ks, inter.phys.kr = a, c, b
    inter.phys.ktw = 0.0
    inter.phys.cohesionBroken = False
    inter.phys.normalAdhesion = inter.phys.shearAdhesion = 1e30
    inter.phys.momentRotationLaw = True

# Critical time step of the stiffest grain: translation sum(kn + ks) over its bonds against its mass,
# rotation sum(kr + ks r^2) against its inertia (2/5 m r^2); a safety factor 0.5.
kt = [0.0] * len(grains)
kr = [0.0] * len(grains)
for i, j, a, b, c in pairs:
    for k in (i, j):
        kt[k] += a + c
        kr[k] += b + c * grains[k][2] ** 2
dt = float("inf")
for k, (_, _, r) in enumerate(grains):
    m = O.bodies[ids[k]].state.mass
    inertia = O.bodies[ids[k]].state.inertia[2]
    if kt[k] > 0:
        dt = min(dt, math.sqrt(m / kt[k]), math.sqrt(inertia / kr[k]))
O.dt = 0.5 * dt


def set_velocity(scale):
    for g, comps in ubar.items():
        st = O.bodies[ids[g]].state
        st.vel = (scale * comps.get("x", 0.0), scale * comps.get("y", 0.0), 0.0)
        st.angVel = (0.0, 0.0, scale * comps.get("rotation", 0.0))


def write_state(path):
    lines = ["grain,x,y,rotation"]
    for k in range(len(grains)):
        st = O.bodies[ids[k]].state
        lines.append(f"{k},{st.pos[0]:.17g},{st.pos[1]:.17g},{st.rot()[2]:.17g}")
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


os.makedirs(os.path.join(out, "states"), exist_ok=True)
started = time.time()
set_velocity(1.0 / (move_iterations * O.dt))
O.run(move_iterations, True)
set_velocity(0.0)
csv = ["threshold,epoch,iterations,unbalanced,time_step"]
k = 0
check = 100
while k < len(thresholds) and time.time() - started < max_seconds:
    O.run(check, True)
    uf = utils.unbalancedForce()
    while k < len(thresholds) and uf <= thresholds[k]:
        write_state(os.path.join(out, "states", f"threshold-{k}.csv"))
        csv.append(f"{thresholds[k]:.17g},{time.time():.17g},{O.iter},{uf:.17g},{O.dt:.17g}")
        print(f"yade_relax: unbalanced force {uf:.3g} <= {thresholds[k]:g} after {O.iter} iterations, "
              f"{time.time() - started:.2f} s", flush=True)
        k += 1
with open(os.path.join(out, "yade.csv"), "w") as fh:
    fh.write("\n".join(csv) + "\n")
if k < len(thresholds):
    print(f"yade_relax: stopped after {max_seconds:g} s at unbalanced force {utils.unbalancedForce():.3g}", flush=True)
