"""The Python FMUs' serialized states are sealed (fmu_src/fmi_guard.py: seal_state): a changed
number is refused, with the reason logged (issue 20).

pythonfmu / pythonfmu3 serialize an FMU state as JSON and hand back whatever bytes they get:
without a check, a digit changed on a disk or by hand is silently restored. For the paper's
controller (FMI 2 and FMI 3), plant and tracker, every N-th digit of a serialized state is
changed to another digit, and every N-th byte set to 0x80 and 0xff; each such state, set
into a fresh instance, is refused (``set FMU state refused``: the checksum, or bytes that are
not a state). Negative control: a changed digit of the input x[1] with the seal's checksum
recomputed is accepted, so the checksum is what refuses. A state whose build
identity differs is refused as another build's. (A refused set is fatal for a Python
instance, docs/failure_policy.md row 5: each corrupted state gets its own instance.)
"""
from __future__ import annotations

import json

import pytest

from rise_cbf.fmi_guard import STATE_SEAL, state_checksum
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance

#: digits changed per FMU (spread over the state), and bytes set to 0x80 / 0xff
DIGITS = 5
BYTES = 2


@pytest.fixture(scope="module")
def python_fmus(fmus, tmp_path_factory):
    """(name, path, FMI version) of the paper's Python FMUs: the session's FMI 2 builds and the
    FMI 3 controller (the build other modules share: n_samples = 20)."""
    fmi3 = build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmi3"), n_samples=20, fmi_version=3)
    return [("controller", fmus["controller"], 2), ("controller", fmi3, 3), ("plant", fmus["plant"], 2),
            ("tracker", fmus["tracker"], 2)]


def _saved(path, version) -> bytes:
    cls = FmuInstance if version == 2 else Fmu3Instance
    with cls(path, "saver") as c:
        for k in range(5):
            c.do_step(k * 1e-3, 1e-3)
        state = c.get_state()
        data = bytes(c.serialize_state(state))
        c.free_state(state)
    return data


def _set_into_fresh(path, version, data: bytes):
    """Set the bytes as a state into a fresh instance: (None, log) if accepted, else (the
    exception, log)."""
    cls = FmuInstance if version == 2 else Fmu3Instance
    with cls(path, "fresh") as c:
        try:
            c.set_state(c.deserialize_state(data))
        except Exception as err:  # noqa: BLE001 -- fmpy raises FMICallException on fmi2Error / fmi3Error
            return err, " ".join(str(line) for line in c.log.lines)
        return None, " ".join(str(line) for line in c.log.lines)


def _reseal(data: bytes) -> bytes:
    state = json.loads(data.decode("utf-8"))
    payload = {k: v for k, v in state.items() if k != STATE_SEAL}
    state[STATE_SEAL]["crc32"] = state_checksum(payload)
    return json.dumps(state).encode("utf-8")


def _changed_digits(data: bytes) -> list:
    """Every N-th digit of the payload (not the seal) changed to another digit, where the bytes
    stay JSON: [(position, bytes)]."""
    end = data.index(STATE_SEAL.encode())
    digits = [i for i in range(end) if chr(data[i]).isdigit()]
    out = []
    for i in digits[::max(1, len(digits) // DIGITS)][:DIGITS]:
        changed = data[:i] + str((int(chr(data[i])) + 1) % 10).encode() + data[i + 1:]
        try:
            json.loads(changed.decode("utf-8"))
        except ValueError:
            changed = data[:i] + str((int(chr(data[i])) + 2) % 10 or 1).encode() + data[i + 1:]
        out.append((i, changed))
    return out


def test_a_changed_number_in_a_python_fmu_state_is_refused(python_fmus):
    accepted, unnamed, controls = [], [], 0
    for name, path, version in python_fmus:
        good = _saved(path, version)
        assert _set_into_fresh(path, version, good)[0] is None  # the good state restores
        for i, changed in _changed_digits(good):
            err, log = _set_into_fresh(path, version, changed)
            if err is None:
                accepted.append((name, version, i))
            elif "checksum (CRC-32) does not match" not in log and "not an FMU state" not in log:
                unnamed.append((name, version, i, log[-300:]))
        step = max(1, len(good) // BYTES)
        for i in range(0, len(good), step):
            for value in (0x80, 0xFF):
                err, log = _set_into_fresh(path, version, good[:i] + bytes([value]) + good[i + 1:])
                if err is None:
                    accepted.append((name, version, i, value))
                elif "set FMU state refused" not in log:
                    unnamed.append((name, version, i, log[-300:]))
        # negative control: the first digit of input x[1] changed: refused, but re-sealed accepted
        i = next(j for j in range(good.index(b'"x[1]": '), len(good)) if chr(good[j]).isdigit())
        changed = good[:i] + str((int(chr(good[i])) + 1) % 10).encode() + good[i + 1:]
        err, log = _set_into_fresh(path, version, changed)
        assert err is not None and "checksum (CRC-32) does not match" in log, (name, version, log[-500:])
        err, log = _set_into_fresh(path, version, _reseal(changed))
        assert err is None, (name, version, log[-500:])
        controls += 1
        # another build's state: the seal's identity differs
        state = json.loads(good.decode("utf-8"))
        state[STATE_SEAL]["build"] = "another-build"
        err, log = _set_into_fresh(path, version, json.dumps(state).encode("utf-8"))
        assert err is not None and "a state of another build" in log, (name, version, log[-500:])
    assert accepted == [] and unnamed == []
    assert controls == len(python_fmus)
