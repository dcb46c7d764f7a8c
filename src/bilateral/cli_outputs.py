"""What ``bilateral run`` writes and says about it: trajectory formats, skipped files, missing signals."""

from __future__ import annotations

from .errors import ConfigError

FORMATS = ("npz", "csv", "mat")
# a batch writes npz only unless asked: its CSV is ~300x the npz and writing it dominated the run
BATCH_FORMATS = ("npz",)


def parse_formats(text: str | None) -> tuple[str, ...] | None:
    """``"npz,csv"`` as a tuple of trajectory formats (None: the default for the run)."""
    if text is None:
        return None
    items = [t.strip().lower() for t in text.split(",") if t.strip()]
    bad = [t for t in items if t not in FORMATS]
    if bad or not items:
        raise ConfigError("--formats", f"{text!r} names no format or an unknown one "
                          f"({', '.join(bad) or 'empty'})", "comma-separated npz, csv, mat")
    return tuple(f for f in FORMATS if f in items)


def lacking_lines(lacking: dict[str, tuple[str, ...]]) -> list[str]:
    """One line per set of missing signals: which metrics it left out."""
    by_signals: dict[tuple[str, ...], list[str]] = {}
    for metric, missing in lacking.items():
        by_signals.setdefault(missing, []).append(metric)
    return [f"not computed (needs {', '.join(sig)}, not recorded; add to --signals): "
            + ", ".join(names) for sig, names in by_signals.items()]


def skipped_note(chosen: tuple[str, ...], asked: tuple[str, ...] | None) -> str:
    """The end of the summary line: the trajectory files not written, and how to ask for them."""
    skipped = [f for f in FORMATS if f not in chosen]
    if not skipped:
        return ""
    why = "a batch writes npz only by default" if asked is None else "not in --formats"
    return (f"; not written: {', '.join('trajectory.' + f for f in skipped)} ({why}; "
            f"ask with --formats {','.join(FORMATS)})")


def writable_out(folder, key: str = "--out"):
    """``folder`` as a Path, created and checked writable now; one line (``--out``) if not.

    Commands call this before their work (a sweep before its calibration), so an output
    folder that cannot be written (under /proc, an existing file, a path under a file) is
    refused at once in one line, exit 2, not by a traceback once the results are ready.
    """
    import os
    import tempfile
    from pathlib import Path

    folder = Path(folder)
    # the folders this check creates are removed again: a run refused later (too large to
    # record, a bad option) leaves nothing behind; the work itself creates them
    created = []
    for parent in (folder, *folder.parents):
        if parent.exists():
            break
        created.append(parent)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
        for made in created:
            os.rmdir(made)
    except OSError as err:
        raise ConfigError(key, f"cannot write the output folder {str(folder)!r}: "
                          f"{err.strerror or err}", "a folder this user can create and write") from None
    return folder
