"""The interface a host sees of each native FMU binary (issue 20): it exports the FMI functions
of its version and nothing else (``nm -D``), and it needs only libc and libm (``readelf -d``'s
NEEDED entries; ``ldd`` adds only the vDSO and the dynamic loader).

The FMI functions are the ``FMI2_Export`` / ``FMI3_Export`` declarations of the headers the
binaries are compiled against (fmpy's c-code). Negative control: a shared library with one
extra exported function and a dependency on another library fails both checks.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("casadi")
for tool in ("gcc", "nm", "readelf", "ldd"):
    if shutil.which(tool) is None:
        pytest.skip(f"no {tool}", allow_module_level=True)

#: Libraries a native FMU may need, and what ldd may add besides them.
ALLOWED_NEEDED = {"libc.so.6", "libm.so.6"}
LDD_EXTRA = re.compile(r"^(linux-vdso\.so\.1|/lib64/ld-linux-x86-64\.so\.2|/lib/ld-linux\S*)$")


def fmi_functions(version: int) -> set:
    """The FMI functions a binary of ``version`` may export (its header's declarations)."""
    from rise_cbf.harness.build.native_toolchain import fmi_headers

    text = (fmi_headers() / f"fmi{version}Functions.h").read_text()
    return set(re.findall(rf"FMI{version}_Export\s+fmi{version}\w+TYPE\s+(fmi{version}\w+)\s*;", text))


def interface_problems(binary: Path, version: int) -> list:
    """What is wrong with a binary's interface: exported names that are not FMI functions, and
    libraries other than libc and libm (as NEEDED entries or in ldd's output)."""
    exported = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True,
                              check=True).stdout.split()
    names = {w for w in exported if re.match(r"^[A-Za-z_]\w*$", w) and len(w) > 1}
    problems = [f"exports {n}" for n in sorted(names - fmi_functions(version))]
    dynamic = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic))
    problems += [f"needs {n}" for n in sorted(needed - ALLOWED_NEEDED)]
    for line in subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout.splitlines():
        lib = line.strip().split(" ")[0]
        if lib and lib not in ALLOWED_NEEDED and not LDD_EXTRA.match(lib):
            problems.append(f"ldd lists {lib}")
    return problems


@pytest.mark.parametrize("name", ["controller-fmi2", "controller-fmi3", "plant-fmi2", "plant-fmi3", "tracker-fmi2"])
def test_a_native_fmu_exports_only_the_fmi_functions_and_needs_only_libc_and_libm(name, native_fmus, tmp_path):
    fmu = native_fmus[name]
    version = int(name[-1])
    with zipfile.ZipFile(fmu) as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/") and n.endswith(".so")]
        z.extractall(tmp_path / "x", binaries)
    assert len(binaries) == 1, binaries
    binary = tmp_path / "x" / binaries[0]
    assert interface_problems(binary, version) == []
    exported = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True).stdout
    assert f"fmi{version}DoStep" in exported and f"fmi{version}SerializeFMU" in exported  # the check sees them


def test_the_interface_check_sees_an_extra_export_and_an_extra_library(tmp_path):
    """Negative control: one exported helper and a dependency on another shared library (built
    here) are both reported."""
    dep_src, src = tmp_path / "dep.c", tmp_path / "extra.c"
    dep_src.write_text("int dep_value(void) { return 1; }\n")
    src.write_text("int dep_value(void);\nint fmi2DoStep(void) { return 0; }\n"
                   "int leaked_helper(void) { return dep_value(); }\n")
    dep, lib = tmp_path / "libdep.so", tmp_path / "extra.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(dep), str(dep_src)], check=True, capture_output=True)
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(lib), str(src), f"-L{tmp_path}", "-ldep",
                    f"-Wl,-rpath,{tmp_path}"], check=True, capture_output=True)
    problems = interface_problems(lib, 2)
    assert "exports leaked_helper" in problems and "needs libdep.so" in problems, problems
    assert any(p.startswith("ldd lists") and "libdep.so" in p for p in problems), problems
