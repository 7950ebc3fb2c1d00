"""The campaign folder: its manifest (``campaign.json``) and the files of each round.

The manifest records a campaign's settings (written before the first runner starts) and its
rounds, so that a campaign resumes where it was interrupted: a round whose plan is the same as
before and whose experiments file is intact is not measured again (:mod:`toolkit.campaign`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from toolkit.errors import UsageError
from toolkit.io import data_sha256, file_sha256, write_json

__all__ = ["MANIFEST", "CampaignFolder"]

MANIFEST = "campaign.json"
"""The record of a campaign's rounds in its folder."""


def _hashed_by_bytes(old: Any, new: dict[str, Any], logs: Sequence[Path]) -> bool:
    """Whether ``old`` are the settings ``new`` as recorded before logs were hashed by their
    content (:func:`toolkit.io.data_sha256`): by the SHA-256 of their bytes. A campaign begun then
    resumes, its measured rounds kept, rather than being refused as another campaign's."""
    if not isinstance(old, dict) or {**old, "logs": new["logs"]} != new:
        return False
    return old.get("logs") == [{"name": p.name, "sha256": file_sha256(p)} for p in logs]


class CampaignFolder:
    """The campaign folder: its manifest, and the files of each round.

    Parameters
    ----------
    path : pathlib.Path
        The folder.
    settings : dict
        The campaign's settings, as its manifest records them: a folder holding a campaign of
        other settings is refused (UsageError), one of the same resumes.
    logs : sequence of path
        The logs given to the campaign (for manifests that hashed them by their bytes).
    """

    def __init__(self, path: Path, settings: dict[str, Any], logs: Sequence[Path] = ()) -> None:
        self.path = path
        self.settings = settings
        self.done: list[dict[str, Any]] = []
        manifest = path / MANIFEST
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text(encoding="utf-8"))
            except ValueError:
                raise UsageError(f"{manifest}: not a campaign manifest (JSON)") from None
            recorded = old.get("settings")
            if isinstance(recorded, dict) and "strategy" not in recorded:
                recorded = {**recorded, "strategy": "grid"}  # begun before adaptive campaigns
            if recorded != settings and not _hashed_by_bytes(recorded, settings, logs):
                raise UsageError(
                    f"{path} holds a campaign with other settings ({manifest}); resume it with "
                    "the same options or choose another --out"
                )
            self.done = list(old.get("rounds", []))
        elif path.exists() and any(path.iterdir()):
            raise UsageError(
                f"{path} exists and holds no campaign ({MANIFEST}); choose another --out"
            )
        path.mkdir(parents=True, exist_ok=True)

    def file(self, index: int, what: str) -> Path:
        """The file of round ``index``: ``roundNN_WHAT`` in the folder.

        Parameters
        ----------
        index : int
            The round [-].
        what : str
            The rest of its name (``identify.parquet``, ``controller.json``, ...).
        """
        return self.path / f"round{index:02d}_{what}"

    def begin(self) -> None:
        """Write the manifest, without rounds, before a runner first measures in the folder:
        from then on it is this campaign's, and resumes with the same options wherever it was
        stopped, in its first round too."""
        if not (self.path / MANIFEST).exists():
            self.write_manifest([])

    def reusable(self, index: int, plan_sha: str) -> dict[str, Any] | None:
        """The recorded round ``index`` when its plan is the same and its log intact.

        Parameters
        ----------
        index : int
            The round [-].
        plan_sha : str
            SHA-256 of the plan the round would measure now.
        """
        if index >= len(self.done):
            return None
        rec = self.done[index]
        log = self.path / rec["log"]
        if rec.get("plan_sha256") != plan_sha or not log.exists():
            return None
        recorded = rec["log_sha256"]  # its content, or its bytes (see _hashed_by_bytes)
        return rec if recorded == data_sha256(log) or recorded == file_sha256(log) else None

    def record(self, index: int, rec: dict[str, Any], rounds: Sequence[Any]) -> None:
        """Write round ``index`` into the manifest; the later rounds stay only if it is the
        round recorded before (a resumed campaign), else they are of another history.

        Parameters
        ----------
        index : int
            The round [-].
        rec : dict
            Its record: plan and log names and hashes, experiments.
        rounds : sequence
            The campaign's rounds so far (dataclasses), the manifest's summary meanwhile.
        """
        if index < len(self.done) and self.done[index] != rec:
            del self.done[index:]
        if index < len(self.done):
            self.done[index] = rec
        else:
            self.done.append(rec)
        self.write_manifest([r.__dict__ for r in rounds])

    def write_manifest(self, summary: Any) -> None:
        """Write the manifest: the settings, the rounds recorded and the campaign's summary.

        Parameters
        ----------
        summary : object
            JSON-serialisable: the rounds so far, or the finished campaign's summary.
        """
        write_json(
            {"settings": self.settings, "rounds": self.done, "summary": summary},
            self.path / MANIFEST,
        )
