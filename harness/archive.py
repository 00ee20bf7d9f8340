"""Zip archives (FMUs, SSP files) opened safely: every member must stay inside the
folder it is extracted to.

Python's :mod:`zipfile` silently rewrites a member called ``../x`` or ``/x`` into the
target folder; a file that names such members was made by a broken or hostile tool, so
it is refused, naming the member, before anything is written. Links are refused too.
"""
from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath

from fmpy import extract


class UnsafeArchiveError(ValueError):
    """An archive member would land outside the extraction folder (or is a link)."""


def check_members(archive: Path) -> None:
    """Refuse an archive with an absolute, ``..`` or link member, naming it."""
    archive = Path(archive)
    try:
        zf = zipfile.ZipFile(archive)
    except zipfile.BadZipFile as err:
        raise UnsafeArchiveError(f"{archive.name}: not a zip archive ({err})") from None
    with zf:
        for info in zf.infolist():
            name = PurePosixPath(info.filename.replace("\\", "/"))
            if name.is_absolute() or ".." in name.parts or (name.parts and name.parts[0].endswith(":")):
                raise UnsafeArchiveError(f"{archive.name}: member '{info.filename}' would be written outside the "
                                         "extraction folder, expected paths inside the archive")
            if (info.external_attr >> 16) & 0o170000 == 0o120000:
                raise UnsafeArchiveError(f"{archive.name}: member '{info.filename}' is a symbolic link, expected "
                                         "files only")


def safe_extract(archive: Path, folder: Path) -> None:
    """Extract every member of ``archive`` into ``folder`` after :func:`check_members`."""
    check_members(archive)
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(Path(folder))


def extract_fmu(fmu: Path) -> str:
    """fmpy's ``extract`` (a new temporary folder) after :func:`check_members`."""
    check_members(fmu)
    return extract(str(fmu))
