#!/usr/bin/python3
"""Reads a run folder's vtk/ back with VTK's own readers and checks it against the run's CSV files:
the grains, one line per interaction, then one per active contact (as many as path.csv's
`contacts`, each between two grains no intact pair joins, overlapping by more than round-off,
its overlap and energy recomputed from the states).

Usage: check_vtk.py RUN_DIR. Exit 0 and one line "ok: ..." if everything matches; otherwise one
line per mismatch (at most 20) and exit 1. Needs python3-vtk9 (Debian).
"""
import csv
import math
import os
import sys
import tomllib
import xml.etree.ElementTree as ET

from vtkmodules.vtkCommonCore import vtkCommand
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

run = sys.argv[1]
problems = []


def fail(message):
    problems.append(message)
    if len(problems) >= 20:
        finish()


def finish():
    if problems:
        for p in problems:
            print("check_vtk: " + p)
        sys.exit(1)


def rows(name):
    with open(os.path.join(run, name), newline="") as f:
        return list(csv.DictReader(f))


grains = rows("model/grains.csv")
pairs = rows("model/pairs.csv")
path = rows("path.csv")
broken_at = {int(r["pair"]): int(r["step"]) for r in rows("model/broken.csv")}  # first step without it
steps = [int(r["step"]) for r in path]
lambdas = {int(r["step"]): float(r["lambda"]) for r in path}
contacts_of = {int(r["step"]): (int(r["contacts"]), float(r["contact"])) for r in path}
with open(os.path.join(run, "scene.toml"), "rb") as f:
    scene = tomllib.load(f)
stiffness = scene.get("contact", {}).get("stiffness", scene.get("interactions", {}).get("a", 1.0))
mu = scene.get("contact", {}).get("friction", 0.0)  # friction: cells carry normal and tangential force, slipping
tangential_stiffness = scene.get("contact", {}).get("tangential_stiffness", stiffness)
contact_cells = 0
ROUND_OFF = 1e-12  # an overlap up to this times r_i + r_j is touching, not contact (docs/model.md, Contact)


def overlapping(xy, radius, joined):
    """(i, j) -> overlap of the grains no intact pair joins, overlap > -1e-9 (r_i + r_j): a cell grid."""
    size = 2 * max(radius)
    cells = {}
    for k, (x, y) in enumerate(xy):
        cells.setdefault((math.floor(x / size), math.floor(y / size)), []).append(k)
    out = {}
    for (cx, cy), members in cells.items():
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in cells.get((cx + dx, cy + dy), []):
                    for i in members:
                        if i < j and (i, j) not in joined:
                            s = radius[i] + radius[j]
                            d = s - math.hypot(xy[j][0] - xy[i][0], xy[j][1] - xy[i][1])
                            if d > -1e-9 * s:
                                out[(i, j)] = d
    return out


def read(file):
    """A PolyData through vtkXMLPolyDataReader; any VTK error or warning is a failure."""
    reader = vtkXMLPolyDataReader()
    messages = []
    for event in (vtkCommand.ErrorEvent, vtkCommand.WarningEvent):
        reader.AddObserver(event, lambda obj, ev, *rest: messages.append(ev))
    reader.SetFileName(file)
    reader.Update()
    if messages or reader.GetErrorCode() != 0:
        fail(f"{file}: VTK reports {messages or reader.GetErrorCode()}")
    return reader.GetOutput()


def array(data, name, where):
    a = data.GetArray(name)
    if a is None:
        fail(f"{where}: no array {name}")
        return []
    return [a.GetValue(k) for k in range(a.GetNumberOfTuples() * a.GetNumberOfComponents())]


def field(poly, name, file):
    values = array(poly.GetFieldData(), name, file + " field data")
    return values[0] if values else None


for step in steps:
    name = f"step-{step:05d}"
    state = rows(f"states/{name}.csv")
    g_file = os.path.join(run, "vtk", f"grains-{step:05d}.vtp")
    b_file = os.path.join(run, "vtk", f"bonds-{step:05d}.vtp")
    g = read(g_file)
    if g.GetNumberOfPoints() != len(grains):
        fail(f"{g_file}: {g.GetNumberOfPoints()} points for {len(grains)} grains")
        continue
    if g.GetNumberOfVerts() != len(grains):
        fail(f"{g_file}: {g.GetNumberOfVerts()} vertices for {len(grains)} grains")
    pd = g.GetPointData()
    radius, rotation = array(pd, "radius", g_file), array(pd, "rotation", g_file)
    ux, uy = array(pd, "ux", g_file), array(pd, "uy", g_file)
    energy = array(pd, "energy", g_file)
    parts = [array(pd, p + "_energy", g_file) for p in ("stretch", "bend", "slide")]
    for k, (grain, s) in enumerate(zip(grains, state)):
        x, y, z = g.GetPoint(k)
        if (x, y, z) != (float(s["x"]), float(s["y"]), 0.0):
            fail(f"{g_file}: grain {k} at {(x, y, z)}, states/{name}.csv says {(s['x'], s['y'])}")
        if radius[k] != float(grain["radius"]) or rotation[k] != float(s["rotation"]):
            fail(f"{g_file}: grain {k} radius/rotation {radius[k]}, {rotation[k]} differ from the CSV files")
        scale = 1e-12 * max(1.0, abs(x), abs(y))
        if abs(ux[k] - (x - float(grain["x"]))) > scale or abs(uy[k] - (y - float(grain["y"]))) > scale:
            fail(f"{g_file}: grain {k} ux, uy = {ux[k]}, {uy[k]} are not x - X, y - Y")
        if abs(energy[k] - sum(p[k] for p in parts)) > 1e-12 * max(1e-300, abs(energy[k])) + 1e-300:
            fail(f"{g_file}: grain {k} energy {energy[k]} is not the sum of its parts")
    if field(g, "lambda", g_file) != lambdas[step] or field(g, "step", g_file) != step:
        fail(f"{g_file}: field data lambda/step differ from path.csv")

    b = read(b_file)
    count, contact_energy = contacts_of[step]
    cells = len(pairs) + count
    if b.GetNumberOfLines() != cells or b.GetNumberOfCells() != cells:
        fail(f"{b_file}: {b.GetNumberOfLines()} lines for {len(pairs)} interactions and {count} contacts (path.csv)")
        continue
    flags = array(b.GetCellData(), "broken", b_file)
    names = ("stretch", "bend", "slide", "energy", "contact", "overlap")
    if mu > 0:
        names += ("normal_force", "tangential_force", "slipping")
    data = {n: array(b.GetCellData(), n, b_file) for n in names}
    if any(len(v) != cells for v in data.values()):
        fail(f"{b_file}: cell data has not one value per cell")
        continue
    lines = b.GetLines()
    lines.InitTraversal()
    from vtkmodules.vtkCommonCore import vtkIdList
    ids = vtkIdList()
    for p, pair in enumerate(pairs):
        lines.GetNextCell(ids)
        ends = (ids.GetId(0), ids.GetId(1)) if ids.GetNumberOfIds() == 2 else None
        if ends != (int(pair["i"]), int(pair["j"])):
            fail(f"{b_file}: line {p} joins {ends}, model/pairs.csv says ({pair['i']}, {pair['j']})")
        expected = 1 if p in broken_at and broken_at[p] <= step else 0
        if flags[p] != expected:
            fail(f"{b_file}: pair {p} broken = {flags[p]}, model/broken.csv says {expected}")
        if data["contact"][p] != 0 or data["overlap"][p] != 0:
            fail(f"{b_file}: pair {p} has contact = {data['contact'][p]}, overlap = {data['overlap'][p]}")
    # The contact cells against every two grains no intact pair joins, recounted from the state.
    xy = [(float(s["x"]), float(s["y"])) for s in state]
    radius = [float(r["radius"]) for r in grains]
    joined = {(int(q["i"]), int(q["j"])) for p, q in enumerate(pairs) if not (p in broken_at and broken_at[p] <= step)}
    near = overlapping(xy, radius, joined)
    seen, total = set(), 0.0
    for c in range(len(pairs), cells):
        lines.GetNextCell(ids)
        i, j = ids.GetId(0), ids.GetId(1)
        where = f"{b_file}: contact cell {c - len(pairs)} ({i}, {j})"
        if data["contact"][c] != 1 or flags[c] != 0 or (data["stretch"][c], data["bend"][c], data["slide"][c]) != (0, 0, 0):
            fail(f"{where}: contact = {data['contact'][c]}, broken = {flags[c]}, strains not 0")
        s_ = radius[i] + radius[j]
        if (i, j) not in near or abs(data["overlap"][c] - near[(i, j)]) > 1e-13 * s_:
            fail(f"{where}: overlap {data['overlap'][c]}, the state gives {near.get((i, j), 'none')}")
        elif data["overlap"][c] <= ROUND_OFF * s_:
            fail(f"{where}: overlap {data['overlap'][c]} is within round-off of touching")
        beyond = data["overlap"][c] - ROUND_OFF * s_  # the law acts on the overlap beyond round-off
        expected = 0.5 * stiffness * beyond * beyond
        if mu > 0:  # Coulomb's bound, the normal law, the slip flag at the bound; the spring's energy too
            fn, ft = data["normal_force"][c], data["tangential_force"][c]
            if abs(fn - stiffness * beyond) > 1e-9 * fn or abs(ft) > mu * fn * (1 + 1e-9):
                fail(f"{where}: normal force {fn} (law {stiffness * beyond}), tangential {ft} (bound {mu * fn})")
            if data["slipping"][c] and abs(abs(ft) - mu * fn) > 1e-9 * mu * fn:
                fail(f"{where}: slips with tangential force {ft}, bound {mu * fn}")
            expected += 0.5 * ft * ft / tangential_stiffness
        if not abs(data["energy"][c] - expected) <= 1e-9 * expected:
            fail(f"{where}: energy {data['energy'][c]} is not k/2 (overlap - 1e-12 (r_i + r_j))^2 = {expected}")
        seen.add((i, j))
        total += data["energy"][c]
    # Every overlap beyond round-off (far from its threshold: 1e-13 of r_i + r_j is the states' own
    # round-off) has its cell; the energies sum to path.csv's `contact`.
    for (i, j), d in near.items():
        s_ = radius[i] + radius[j]
        if (i, j) not in seen and d > (ROUND_OFF + 1e-13) * s_:
            fail(f"{b_file}: grains ({i}, {j}) overlap by {d} and have no contact cell")
    if abs(total - contact_energy) > 1e-12 * abs(contact_energy) + 1e-300:
        fail(f"{b_file}: contact cells' energy {total}, path.csv's contact {contact_energy}")
    contact_cells += count
    for k in range(len(grains)):
        if b.GetPoint(k) != g.GetPoint(k):
            fail(f"{b_file}: point {k} is not grain {k}'s centre")
            break

for kind in ("grains", "bonds"):
    pvd = os.path.join(run, "vtk", kind + ".pvd")
    root = ET.parse(pvd).getroot()
    sets = root.findall("./Collection/DataSet")
    listed = [int(d.get("timestep")) for d in sets]
    if root.get("type") != "Collection" or listed != steps:
        fail(f"{pvd}: lists steps {listed[:5]}... ({len(listed)}), path.csv has {len(steps)}")
    for d in sets:
        if d.get("file") != f"{kind}-{int(d.get('timestep')):05d}.vtp" or not os.path.exists(
                os.path.join(run, "vtk", d.get("file"))):
            fail(f"{pvd}: data set {d.get('file')} is not the step's file")

finish()
print(f"ok: {len(steps)} steps, {len(grains)} grains, {len(pairs)} interactions, {contact_cells} contact cells, "
      f"{len(broken_at)} broken")
