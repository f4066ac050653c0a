"""The services the routes and the viewer call, built around one plain state.

Dependencies point one way: routes (and the viewer) -> these services -> the plain state
(:class:`app.state.AppState`), as the FastAPI full-stack template's ``deps.py`` hands a
session to its CRUD functions. The routes receive them through :mod:`app.deps`.

- ``camera``: camera views and their own cache (:class:`app.camera.CameraStore`);
- ``prefetcher``: computes the next frames while playing (:class:`app.prefetch.Prefetcher`);
- ``player``: advances the frame while playing (:class:`app.player.Player`; it listens to
  the state and wakes when playing starts);
- ``finetune``: starts finetune jobs (:class:`app.finetune.Finetuner`).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.camera import CameraStore
from app.finetune import Finetuner
from app.player import Player
from app.prefetch import Prefetcher
from app.state import AppState


@dataclass(frozen=True, eq=False)
class Services:
    state: AppState
    camera: CameraStore
    prefetcher: Prefetcher
    player: Player
    finetune: Finetuner

    @classmethod
    def around(cls, state: AppState) -> Services:
        prefetcher = Prefetcher(state)
        return cls(
            state=state,
            camera=CameraStore(state),
            prefetcher=prefetcher,
            player=Player(state, prefetcher),
            finetune=Finetuner(state),
        )

    def close(self) -> None:
        """Close the state (long-polls return, the work queue stops), then the threads."""
        self.state.close()
        self.player.stop()
        self.prefetcher.stop()
        self.camera.close()
