"""The loaded weights kept in memory for "Reset", and "Save as" that never overwrites.

The checkpoint file the server loaded is read once and never written: finetuning works on
copies of the model, "Reset" builds a fresh copy of the pristine model kept here, and
"Save as" refuses the loaded path, any path that exists, and any path outside the save
folder (requests come from the network; they must not create files anywhere). Saving is atomic: the
checkpoint is written to a temp file in the target folder, then hard-linked to the target
name (``os.link`` fails if the name exists, so two concurrent saves cannot both win), then
the temp name is removed.

Names are restricted: every part of the path below the save folder must match
:data:`SAFE_NAME` (letters, digits, ``.``, ``_``, ``-``; 1 to 64 characters; not starting
with ``.``), else :class:`BadSaveName` (422). A write that fails for lack of space (or any
other ``OSError``) is :class:`SaveFailed` (507), and so is a save that would take the folder
past ``max_saves`` checkpoints or ``max_save_mb`` megabytes (checkpoint files directly in
the save folder and its subfolders, counted at each save).
"""

from __future__ import annotations

import copy
import errno
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import torch

from flowcore.model.config import ModelConfig

CHECKPOINT_SUFFIXES = (".pt", ".pth", ".ckpt")


SAFE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}")
MAX_SCANNED_FILES = 10_000  # the quota scan stops here (and refuses: the folder is too full)


class SaveRefused(ValueError):
    """A Save-as target that cannot be used (no name, outside the save folder, not a
    checkpoint suffix, no such folder, not writable): the request is at fault (422)."""


class SaveConflict(SaveRefused):
    """A Save-as target that exists or is the loaded checkpoint: it would overwrite (409)."""


class BadSaveName(SaveRefused):
    """A Save-as name outside the safe character set (or too long)."""


class SaveFailed(SaveRefused):
    """The disk is full, the write failed, or the save folder's quota is reached."""


@dataclass(frozen=True)
class ModelOrigin:
    """Where the served weights came from: a checkpoint file, or untrained (seeded) weights."""

    checkpoint_path: Path | None
    untrained: bool
    note: str | None = None


class ModelStore:
    def __init__(
        self,
        model: torch.nn.Module,
        model_config: ModelConfig,
        origin: ModelOrigin,
        *,
        save_dir: Path | None = None,
        max_saves: int = 20,
        max_save_mb: float = 500.0,
    ):
        # A private deep copy: nothing that runs later (finetuning mutates models in place)
        # can reach these tensors.
        self._pristine = copy.deepcopy(model).eval()
        self.model_config = model_config
        self.origin = origin
        self.save_dir = Path(os.path.realpath(save_dir if save_dir is not None else Path.cwd()))
        self.max_saves = max_saves
        self.max_save_mb = max_save_mb

    def fresh_model(self) -> torch.nn.Module:
        """A new copy of the loaded weights (for "Reset")."""
        return copy.deepcopy(self._pristine).eval()

    def pristine_state_dict(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self._pristine.state_dict().items()}

    def check_save_target(self, path: str | Path) -> Path:
        """The absolute target path, or SaveRefused saying why it cannot be used."""
        raw = str(path)
        if not raw.strip() or "\x00" in raw:
            raise SaveRefused("give a file name to save to (for example tuned.pt)")
        p = Path(raw)
        if not p.is_absolute():
            p = self.save_dir / p
        p = Path(os.path.normpath(p))
        _check_names(p, self.save_dir)
        real_parent = Path(os.path.realpath(p.parent))
        if real_parent != self.save_dir and self.save_dir not in real_parent.parents:
            raise SaveRefused(
                f"{p}: outside the save folder {self.save_dir}; give a name or a path inside it"
            )
        if p.suffix not in CHECKPOINT_SUFFIXES:
            raise SaveRefused(f"{p}: checkpoint file names end in {', '.join(CHECKPOINT_SUFFIXES)}")
        loaded = self.origin.checkpoint_path
        if loaded is not None and _same_file(p, loaded):
            raise SaveConflict(
                f"{p}: is the loaded checkpoint; it is never overwritten, choose a new file"
            )
        if p.exists() or p.is_symlink():
            raise SaveConflict(f"{p}: already exists; Save as never overwrites, choose a new file")
        if not p.parent.is_dir():
            raise SaveRefused(f"{p.parent}: folder does not exist")
        if not os.access(p.parent, os.W_OK):
            raise SaveRefused(f"{p.parent}: folder is not writable")
        return p

    def save_as(self, path: str | Path, model: torch.nn.Module, **extra) -> Path:
        """Write ``model`` (with this store's config) to a new file ``path``, atomically."""
        from flowcore.train.checkpoint import save_checkpoint

        target = self.check_save_target(path)
        self._check_quota()
        try:
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.saving-")
        except OSError as exc:
            raise _failed(target, exc) from None
        os.close(fd)
        try:
            try:
                save_checkpoint(tmp, model, self.model_config, **extra)
            except OSError as exc:
                raise _failed(target, exc) from None
            try:
                os.link(tmp, target)
            except FileExistsError:
                raise SaveConflict(
                    f"{target}: already exists; Save as never overwrites, choose a new file"
                ) from None
            except OSError as exc:
                raise _failed(target, exc) from None
        finally:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        return target

    def saved(self) -> tuple[int, int]:
        """(count, total bytes) of the checkpoint files under the save folder."""
        count = total = 0
        for root, dirs, files in os.walk(self.save_dir):
            dirs[:] = [d for d in dirs if not d.startswith(".")]
            for name in files:
                if name.endswith(CHECKPOINT_SUFFIXES):
                    try:
                        total += os.stat(os.path.join(root, name)).st_size
                    except OSError:
                        continue
                    count += 1
                    if count >= MAX_SCANNED_FILES:
                        return count, total
        return count, total

    def _check_quota(self) -> None:
        count, total = self.saved()
        if count >= self.max_saves:
            raise SaveFailed(
                f"{self.save_dir}: holds {count} checkpoints, the limit for Save as is "
                f"{self.max_saves}; remove some first"
            )
        if total >= self.max_save_mb * 1e6:
            raise SaveFailed(
                f"{self.save_dir}: checkpoints there take {total / 1e6:.0f} MB, the limit for "
                f"Save as is {self.max_save_mb:.0f} MB; remove some first"
            )


def _check_names(p: Path, save_dir: Path) -> None:
    try:
        parts = p.relative_to(save_dir).parts
    except ValueError:
        return  # outside the save folder: refused next, with that reason
    for part in parts:
        if not SAFE_NAME.fullmatch(part):
            shown = part if len(part) <= 40 else f"{part[:40]}... ({len(part)} characters)"
            raise BadSaveName(
                f"{shown!r}: not a safe file name; use 1 to 64 letters, digits, '.', '_' or "
                "'-', not starting with '.'"
            )


def _failed(target: Path, exc: OSError) -> SaveFailed:
    why = "the disk is full" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else exc.strerror
    return SaveFailed(f"{target}: could not be written ({why}); nothing was saved")


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return Path(os.path.realpath(a)) == Path(os.path.realpath(b))
