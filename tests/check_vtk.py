#!/usr/bin/python3
"""Reads a run folder's vtk/ back with VTK's own readers and checks it against the run's CSV files.

Usage: check_vtk.py RUN_DIR. Exit 0 and one line "ok: ..." if everything matches; otherwise one
line per mismatch (at most 20) and exit 1. Needs python3-vtk9 (Debian).
"""
import csv
import os
import sys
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
    if b.GetNumberOfLines() != len(pairs) or b.GetNumberOfCells() != len(pairs):
        fail(f"{b_file}: {b.GetNumberOfLines()} lines for {len(pairs)} interactions")
        continue
    flags = array(b.GetCellData(), "broken", b_file)
    for name_ in ("stretch", "bend", "slide", "energy", "contact"):
        if len(array(b.GetCellData(), name_, b_file)) != len(pairs):
            fail(f"{b_file}: cell data {name_} has not one value per interaction")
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
print(f"ok: {len(steps)} steps, {len(grains)} grains, {len(pairs)} interactions, {len(broken_at)} broken")
