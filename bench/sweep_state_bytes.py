"""Every byte of the native controllers' serialized FMU state set to 0x80 and to 0xff, one at
a time, through a bare fmpy host (issue 20's figure): how many corrupted states are refused,
accepted, or crash the process.

Each corrupted state is deserialized, set and stepped once in a child process per FMI
version; a crash ends that child and is reported with the byte it was at. Usage::

    python bench/sweep_state_bytes.py [--every N]   # N > 1: every N-th byte (a quicker sample)
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from rise_cbf.harness.build.native_controller import build_native_controller
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION

CHILD = r'''
import json, sys
import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.fmi1 import FMICallException
from fmpy import extract

path, version, every = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
md = read_model_description(path)
folder = extract(path)
cls = FMU2Slave if version == 2 else FMU3Slave
fmu = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
fmu.instantiate()
if version == 2:
    fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()
else:
    fmu.enterInitializationMode(startTime=0.0); fmu.exitInitializationMode()
x = {v.name: v.valueReference for v in md.modelVariables}
set_real = fmu.setReal if version == 2 else fmu.setFloat64
inputs = [x[n] for n in ("x[1]", "x[2]", "u_nom[1]", "u_nom[2]")]
t, h = 0.0, 1e-4
for k in range(300):
    set_real(inputs, [0.01 * np.sin(k * h), 0.01 * np.cos(k * h), 1.0, -0.5])
    fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h); t += h
get = fmu.getFMUstate if version == 2 else fmu.getFMUState
serialize = fmu.serializeFMUstate if version == 2 else fmu.serializeFMUState
deserialize = fmu.deSerializeFMUstate if version == 2 else fmu.deserializeFMUState
set_state = fmu.setFMUstate if version == 2 else fmu.setFMUState
good = bytes(serialize(get()))
counts = {"bytes": len(good), "corrupted": 0, "refused": 0, "accepted": 0}
for i in range(0, len(good), every):
    for value in (0x80, 0xFF):
        if good[i] == value:
            continue
        counts["corrupted"] += 1
        print(f"at {i}", file=sys.stderr, flush=True)
        try:
            state = deserialize(good[:i] + bytes([value]) + good[i + 1:])
        except FMICallException:
            counts["refused"] += 1
            continue
        counts["accepted"] += 1
        set_state(state)
        try:
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException:
            pass
        set_state(deserialize(good))
print(json.dumps(counts))
'''


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=1, help="every N-th byte (default 1: all)")
    args = parser.parse_args(argv)
    if args.every < 1:
        parser.error(f"--every: got {args.every}, expected an integer >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        for version in (2, 3):
            fmu = build_native_controller(PAPER_DESCRIPTION, Path(tmp) / f"fmi{version}", fmi_version=version)
            done = subprocess.run([sys.executable, "-c", CHILD, str(fmu), str(version), str(args.every)],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                last = (done.stderr.strip().splitlines() or ["before the sweep"])[-1]
                print(f"FMI {version}: the host died (exit {done.returncode}) {last}")
                continue
            counts = json.loads(done.stdout.strip().splitlines()[-1])
            print(f"FMI {version}: {counts['bytes']} bytes, {counts['corrupted']} corrupted states: "
                  f"{counts['refused']} refused, {counts['accepted']} accepted, 0 crashes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
