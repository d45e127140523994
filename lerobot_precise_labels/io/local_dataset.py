"""A local LeRobot dataset's files, checked before it is opened.

LeRobot (0.6.1) treats a file missing under ``root`` as one still to download and asks the Hub
for it (``snapshot_download``), so a deleted video ends in a connection error that names no
file, and a truncated parquet or a broken ``info.json`` in a library traceback. Every command
that reads a local dataset checks it here first, reading only metadata and parquet footers:
missing or damaged files are named, and nothing reaches for the network.
"""

from __future__ import annotations

import json
from pathlib import Path


class DatasetFilesError(ValueError):
    """A local dataset's file is missing or damaged; the message names it."""


def _footer_ok(path: Path) -> str | None:
    import pyarrow.parquet as pq

    try:
        pq.read_metadata(path)
    except Exception as e:  # noqa: BLE001  (pyarrow raises several kinds for a damaged footer)
        return f"{path}: not a readable parquet file ({type(e).__name__}: {e})"
    return None


def check_local_dataset(root: Path) -> dict:
    """Refuse ``root`` unless its metadata, every episode's data file and every video file it
    references exist and the parquet files are readable; returns ``meta/info.json``."""
    import pyarrow.parquet as pq

    root = Path(root)
    info_file = root / "meta" / "info.json"
    if not info_file.is_file():
        raise DatasetFilesError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    try:
        info = json.loads(info_file.read_text())
        data_path, video_path = info["data_path"], info.get("video_path")
        features = info["features"]
    except (ValueError, KeyError, TypeError) as e:
        raise DatasetFilesError(f"{info_file}: not a valid LeRobot info.json ({type(e).__name__}: {e})") from None
    episode_files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not episode_files:
        raise DatasetFilesError(f"{root / 'meta' / 'episodes'}: no episode metadata (meta/episodes/*/*.parquet)")
    video_keys = [k for k, f in features.items() if isinstance(f, dict) and f.get("dtype") == "video"]
    needed: dict[Path, str] = {}
    for f in episode_files:
        if problem := _footer_ok(f):
            raise DatasetFilesError(problem)
        table = pq.read_table(f).to_pylist()
        for ep in table:
            where = f"episode {ep.get('episode_index')}"
            try:
                needed.setdefault(root / data_path.format(chunk_index=ep["data/chunk_index"],
                                                          file_index=ep["data/file_index"]), where)
                for key in video_keys:
                    needed.setdefault(root / video_path.format(video_key=key,
                                                               chunk_index=ep[f"videos/{key}/chunk_index"],
                                                               file_index=ep[f"videos/{key}/file_index"]),
                                      f"{where}, {key}")
            except KeyError as e:
                raise DatasetFilesError(f"{f}: {where} lacks the column {e}") from None
    missing = [(p, w) for p, w in needed.items() if not p.is_file() or p.stat().st_size == 0]
    if missing:
        shown = "; ".join(f"{p} ({w})" for p, w in missing[:5])
        raise DatasetFilesError(f"{root}: {len(missing)} file(s) missing or empty: {shown}"
                                f"{' ...' if len(missing) > 5 else ''} (a local dataset is never completed "
                                "from the Hub: restore the files or make the dataset again)")
    for p in needed:
        if p.suffix == ".parquet" and (problem := _footer_ok(p)):
            raise DatasetFilesError(problem)
    return info
