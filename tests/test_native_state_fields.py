"""A native FMU's serialized state whose checksum matches but one field breaks an invariant is
refused, the field named (issue 20): what the checksum alone cannot do.

For each native FMU (the paper's controller FMI 2 and 3, the paper plant FMI 2 and 3, the spiral
tracker) a state is saved after some steps, one field is set to a value its invariant forbids
(an active-set count beyond the QP's size, a ring index outside the window, a flag of 2, a NaN
in the observer's state, a string without its terminating 0, a cached evaluation that is not the
model's, a time the next step cannot start at ...), the CRC-32C in the header is recomputed
("re-sealed"), and the bytes are deserialized: refused (fmi2Error / fmi3Error) with a log line
``refused the state: field '<name>'``; the instance then restores the good state and steps on.
A state with another build identity is refused as such. Negative control: a re-sealed state
whose changed field has no invariant (an input) is accepted, so the field checks are what
refuses. The fields' offsets come from the FMU's own sources (offsetof, compiled with gcc).
"""
from __future__ import annotations

import importlib.util
import math
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import pytest

from fmpy import read_model_description

from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance

if importlib.util.find_spec("casadi") is None:  # found, not imported: a sanitized run cannot load it
    pytest.skip("no casadi", allow_module_level=True)
if shutil.which("gcc") is None:
    pytest.skip("no gcc", allow_module_level=True)

#: Serialized state header (fmu_src/fmi_glue/glue_common.c): tag 8, size 8, format 4, CRC-32C 4, build 8.
HEADER = 32
H = 1e-3


def _crc_table() -> list:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 & -(crc & 1))
        table.append(crc)
    return table


CRC_TABLE = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), as the native FMUs' state header holds it."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = CRC_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def reseal(state: bytearray) -> bytes:
    state[20:24] = crc32c(bytes(state[HEADER:])).to_bytes(4, "little")
    return bytes(state)


#: Per kind: the state type, its header, the states to make: ([(C field, kind of value, bad value),
#: ...], the field the refusal names), and the negative control's field. Kinds: 'i' int, 'd'
#: double, 'c' every character of a string.
KINDS = {
    "controller": ("nc_state_t", "nc_filter.h", [
        ([("d.qp_warm_n", "i", 99)], "d.qp_warm_n"),
        ([("d.qp_warm_n", "i", 1), ("d.qp_warm[0]", "i", 10 ** 6)], "d.qp_warm[0]"),
        ([("meter.head", "i", 5000)], "meter.head"),
        ([("meter.count", "i", -1)], "meter.count"),
        ([("mode", "i", 7)], "mode"),
        ([("built", "i", 2)], "built"),
        ([("d.xh[0]", "d", math.nan)], "d.xh[0]"),
        ([("d.t_next", "d", 123.0)], "d.t_next"),
        ([("meter.h[0]", "d", -1.0)], "meter.h[0]"),
        ([("rate", "d", 0.5)], "rate"),
        ([("init_message", "c", ord("x"))], "init_message"),
    ], ("rv[VR_X[0]]", "d", 0.25)),
    "plant": ("np_state_t", "plant_core.h", [
        ([("d_valid", "i", 7)], "d_valid"),
        ([("x[0]", "d", math.inf)], "x[0]"),
        ([("integrator", "c", ord("y"))], "integrator"),
        ([("built", "i", 3)], "built"),
        ([("substeps", "i", 0)], "p"),
    ], ("u[0]", "d", 0.25)),
    "tracker": ("tr_state_t", None, [
        ([("built", "i", 2)], "built"),
        ([("xd[0]", "d", 100.0)], "xd[0]"),
        ([("gain", "d", -1.0)], "gain"),
        ([("init_message", "c", ord("z"))], "init_message"),
    ], ("x[0]", "d", 0.25)),
}


def offsets(fmu: Path, kind: str, folder: Path) -> dict:
    """The byte offsets and sizes of the fields KINDS[kind] changes, from the FMU's sources
    (offsetof and sizeof), and the state's size."""
    from rise_cbf.harness.build.native_toolchain import fmi_headers

    struct_name, header, fields, control = KINDS[kind]
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    src = folder / "sources"
    names = [f for writes, _ in fields for f, _, _ in writes] + [control[0]]
    if header is None:  # the tracker's state type is local to tracker.c: include it whole, with the glue
        body, link = '#include "tracker.c"\n', [str(p) for p in sorted(src.glob("*.c")) if p.name != "tracker.c"]
    else:
        body, link = f'#include "{header}"\n', []
    prints = "".join(f'    printf("%zu %zu\\n", (size_t)((char*)&s.{n} - (char*)&s), sizeof s.{n});\n' for n in names)
    program = folder / "offsets.c"
    program.write_text(f"#include <stddef.h>\n#include <stdio.h>\n{body}static {struct_name} s;\nint main(void) {{\n"
                       f'{prints}    printf("%zu 0\\n", sizeof s);\n    return 0;\n}}\n')
    exe = folder / "offsets"
    proc = subprocess.run(["gcc", "-std=c99", "-w", f"-I{src}", f"-I{fmi_headers()}", "-o", str(exe), str(program), *link, "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    return {n: tuple(int(v) for v in row.split()) for n, row in zip(names + ["sizeof"], rows)}


def put(state: bytearray, where: tuple, kind: str, value) -> None:
    """Write value into the field at (offset, size): an int, a double, or every character."""
    at, size = HEADER + where[0], where[1]
    if kind == "i":
        state[at:at + 4] = struct.pack("<i", value)
    elif kind == "d":
        state[at:at + 8] = struct.pack("<d", value)
    else:
        state[at:at + size] = bytes([value]) * size


@pytest.fixture(scope="module", params=["controller-fmi2", "controller-fmi3", "plant-fmi2", "plant-fmi3",
                                        "tracker-fmi2"])
def built(request, native_fmus, tmp_path_factory):
    folder = tmp_path_factory.mktemp(request.param)
    fmu = native_fmus[request.param]
    kind = request.param.split("-")[0]
    return request.param, fmu, offsets(fmu, kind, folder / "offsets")


def _steps(c, md, version: int, k0: int, n: int) -> None:
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    vrs = [v.valueReference for v in inputs]
    set_real = c.fmu.setReal if version == 2 else c.fmu.setFloat64
    for k in range(k0, k0 + n):
        set_real(vrs, [0.01 * math.sin(k * H + i) for i in range(len(vrs))])
        c.do_step(k * H, H)


def test_a_resealed_state_with_a_broken_invariant_is_refused_naming_the_field(built):
    name, fmu, offs = built
    kind = name.split("-")[0]
    md = read_model_description(str(fmu), validate=False)
    version = 3 if md.fmiVersion.startswith("3") else 2
    cls = FmuInstance if version == 2 else Fmu3Instance
    with cls(fmu, "s") as c:
        _steps(c, md, version, 0, 30)
        get, serialize, deserialize, set_state = (
            (c.fmu.getFMUstate, c.fmu.serializeFMUstate, c.fmu.deSerializeFMUstate, c.fmu.setFMUstate)
            if version == 2 else
            (c.fmu.getFMUState, c.fmu.serializeFMUState, c.fmu.deserializeFMUState, c.fmu.setFMUState))
        good = bytes(serialize(get()))
        assert len(good) == HEADER + offs["sizeof"][0]
        set_state(deserialize(reseal(bytearray(good))))  # re-sealing alone changes nothing
        missed = []
        for writes, named in KINDS[kind][2]:
            bad = bytearray(good)
            for field, vkind, value in writes:
                put(bad, offs[field], vkind, value)
            c.log.lines.clear()
            try:
                deserialize(reseal(bad))
                missed.append((field, "accepted"))
                continue
            except Exception:  # noqa: BLE001 -- fmpy raises FMICallException on fmi2Error / fmi3Error
                pass
            text = " ".join(str(line) for line in c.log.lines)
            if f"refused the state: field '{named}" not in text:
                missed.append((field, text[-300:]))
        assert missed == []
        # another build: the build identity in the header differs
        other = bytearray(good)
        other[24] ^= 0xFF
        c.log.lines.clear()
        with pytest.raises(Exception, match=r"[Ee]rror"):  # noqa: PT011 -- fmpy's FMICallException
            deserialize(bytes(other))
        assert any("a state of another build" in str(line) for line in c.log.lines), list(c.log.lines)
        # the instance stays usable: the good state restored, the steps go on
        set_state(deserialize(good))
        _steps(c, md, version, 30, 5)
        # negative control: an input changed and re-sealed has no invariant to break: accepted
        field, vkind, value = KINDS[kind][3]
        changed = bytearray(good)
        put(changed, offs[field], vkind, value)
        set_state(deserialize(reseal(changed)))
        _steps(c, md, version, 30, 1)
