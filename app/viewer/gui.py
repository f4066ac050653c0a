"""The viser GUI panel: frame navigation, views, numbers, loss weights, finetuning.

Every control writes to the shared :class:`app.state.AppState`; the viewer writes the
state back into the controls when it changes elsewhere (the web page, the REST API). While
it does, a thread-local flag keeps the control's own callback from echoing the value back,
so a value set by the page is never re-sent as if the user had moved the slider.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import cv2
import numpy as np
import viser

from app.jobs import MAX_FINETUNE_STEPS, FinetuneJob, JobConflict
from app.model_store import SaveRefused
from app.schemas import EXTRACT_MAX_DEPTH
from app.services import Services
from app.state import LOSS_WEIGHT_FIELDS, MAX_FPS, MIN_FPS
from app.viewer.camera_panel import CameraPanel
from app.viewer.encoded import EncodedImage, encode_jpeg, show_encoded
from app.viewer.scene import POINT_COLOURINGS, SceneOptions
from app.views import FLOW_VIEWS, LAYER_VIEWS, MASK_VIEWS, viewer_point_legend
from flowcore.conventions import yaw_of
from flowcore.pipeline import PairResult
from flowcore.viz import FLOW_FULL_SCALE_CELLS, flow_legend

GUI_IMAGE_PX = 200
EXTRACT_FLOWS = ("model", "gt", "dis")
WEIGHT_MAX = 10.0
# Loss-weight sliders run on log10(weight): the defaults span 1 (data) to 0.003 (motion,
# spatial; see LossConfig), which a linear slider cannot resolve. The leftmost position
# means 0 (the term off).
LOG_WEIGHT_MIN, LOG_WEIGHT_MAX, LOG_WEIGHT_STEP = -4.0, 1.0, 0.05


def weight_to_slider(weight: float) -> float:
    """Slider position (log10 of the weight, LOG_WEIGHT_MIN for 0) of a loss weight."""
    if weight <= 10.0**LOG_WEIGHT_MIN:
        return LOG_WEIGHT_MIN
    return min(math.log10(weight), LOG_WEIGHT_MAX)


def slider_to_weight(position: float) -> float:
    """Loss weight of a slider position: 10**position, 0 at the leftmost position."""
    if position <= LOG_WEIGHT_MIN + 1e-9:
        return 0.0
    return float(10.0 ** min(position, LOG_WEIGHT_MAX))


class ViewerGui:
    def __init__(
        self, server: viser.ViserServer, services: Services, *, on_scene_option: Callable[[], None]
    ):
        self.server = server
        self.services = services
        self.state = state = services.state
        self._on_scene_option = on_scene_option
        self._local = threading.local()
        self._shown: dict[str, EncodedImage] = {}
        gui = server.gui
        cur = state.current
        n = len(state.sequence(cur.seq))

        with gui.add_folder("Frame"):
            self.frame_slider = gui.add_slider(
                "Frame", min=0, max=max(n - 1, 1), step=1, initial_value=cur.frame
            )
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.step_buttons = gui.add_button_group("Step", ("< Prev", "Next >"))
            self.fps_slider = gui.add_slider(
                "Frames/s", min=MIN_FPS, max=MAX_FPS, step=0.5, initial_value=cur.fps
            )
            self.busy = gui.add_progress_bar(100.0, animated=True, visible=False)
            self.frame_info = gui.add_markdown(self._frame_line(cur.seq, cur.frame, n))
        with gui.add_folder("Scene"):
            self.point_colour = gui.add_dropdown("Points", POINT_COLOURINGS, initial_value="height")
            self.point_legend = gui.add_markdown(point_legend_markdown())
            self.ground_view = gui.add_dropdown(
                "Ground",
                (*FLOW_VIEWS[:3], *MASK_VIEWS, *LAYER_VIEWS),
                initial_value="max_height",
            )
            self.show_arrows = gui.add_checkbox("Flow arrows", True)
        with gui.add_folder("Extraction"):
            self.extract_on = gui.add_checkbox("Colour by level", False)
            self.extract_depth = gui.add_slider(
                "Depth", min=1, max=EXTRACT_MAX_DEPTH, step=1, initial_value=2
            )
            self.extract_flow = gui.add_dropdown("Flow", EXTRACT_FLOWS, initial_value="dis")
            self.extract_cells = gui.add_dropdown(
                "Cells", ("occupied", "obstacles"), initial_value="occupied"
            )
            self.extract_info = gui.add_markdown(
                "*recursive rigid-motion extraction: level 0 = ego motion (grey), then one "
                "colour per moving object; tick the box to colour the scan and the grid*"
            )
        with gui.add_folder("Numbers"):
            self.numbers = gui.add_markdown("*frame 0 has no pair: step to frame 1*")
        with gui.add_folder("Views"):
            tabs = gui.add_tab_group()
            self.images: dict[str, viser.GuiImageHandle] = {}
            blank = np.zeros((GUI_IMAGE_PX, GUI_IMAGE_PX, 3), np.uint8)
            with tabs.add_tab("Flows"):
                self.legend = gui.add_image(
                    flow_legend(96),
                    label=f"colour wheel: hue = direction, rim = {FLOW_FULL_SCALE_CELLS:g} cells",
                    format="png",
                )
                for name in FLOW_VIEWS:
                    self.images[name] = gui.add_image(blank, label=name, format="jpeg")
            with tabs.add_tab("Masks"):
                for name in MASK_VIEWS:
                    self.images[name] = gui.add_image(
                        blank, label=f"{name} (white = 1)", format="jpeg"
                    )
            with tabs.add_tab("Layers"):
                for name in LAYER_VIEWS:
                    self.images[name] = gui.add_image(blank, label=name, format="jpeg")
            with tabs.add_tab("Camera"):
                self.camera = CameraPanel(
                    gui, on_change=on_scene_option, flows=services.camera.flow_sources
                )
        with gui.add_folder("Loss weights"):
            weights = state.loss_weights()
            gui.add_markdown("log10 of each weight; far left = 0 (term off)")
            self.weight_sliders = {
                name: gui.add_slider(
                    f"{name} (log10)",
                    min=LOG_WEIGHT_MIN,
                    max=LOG_WEIGHT_MAX,
                    step=LOG_WEIGHT_STEP,
                    initial_value=weight_to_slider(weights[name]),
                )
                for name in LOSS_WEIGHT_FIELDS
            }
            s = state.finetune_settings
            self.sigma_slider = gui.add_slider(
                "blur sigma (cells)", min=0.0, max=8.0, step=0.1, initial_value=s.sigma_cells
            )
        with gui.add_folder("Finetune"):
            self.ft_steps = gui.add_number(
                "Steps K", s.steps, min=1, max=MAX_FINETUNE_STEPS, step=1
            )
            self.ft_lr = gui.add_number("Learning rate", s.lr, min=1e-8, max=1e-2, step=1e-6)
            self.ft_button = gui.add_button("Finetune step", icon=viser.Icon.PLAYER_TRACK_NEXT)
            self.ft_progress = gui.add_progress_bar(0.0, visible=False)
            self.ft_terms = gui.add_markdown("*no finetune run yet*")
            self.ft_curve = gui.add_uplot(
                (np.zeros(1), np.zeros(1)),
                ({"label": "step"}, {"label": "total loss", "stroke": "#e8590c", "width": 2}),
                title="finetune: total loss per step",
                aspect=1.6,
            )
            self.reset_button = gui.add_button(
                "Reset to loaded checkpoint", icon=viser.Icon.RESTORE
            )
            self.save_path = gui.add_text("Save as", "finetuned.pt")
            self.save_button = gui.add_button("Save as new file", icon=viser.Icon.DEVICE_FLOPPY)
            self.model_line = gui.add_markdown("")
        self._wire()
        self.sync_model()

    # -- callbacks: controls -> state ------------------------------------------------------------
    def _echo(self) -> bool:
        """True while the viewer itself is writing a value into a control."""
        return getattr(self._local, "syncing", False)

    def _wire(self) -> None:
        st = self.state

        @self.frame_slider.on_update
        def _(_) -> None:
            if not self._echo():
                st.set_current(frame=int(self.frame_slider.value))

        @self.play_button.on_click
        def _(_) -> None:
            st.set_current(playing=not st.current.playing)

        @self.step_buttons.on_click
        def _(event) -> None:
            st.step(-1 if event.target.value.startswith("<") else 1)

        @self.fps_slider.on_update
        def _(_) -> None:
            if not self._echo():
                st.set_current(fps=float(self.fps_slider.value))

        for handle in (
            self.point_colour,
            self.ground_view,
            self.show_arrows,
            self.extract_on,
            self.extract_depth,
            self.extract_flow,
            self.extract_cells,
        ):
            handle.on_update(lambda _: self._on_scene_option())

        for name, slider in self.weight_sliders.items():
            slider.on_update(self._weight_callback(name, slider))

        @self.sigma_slider.on_update
        def _(_) -> None:
            if not self._echo():
                st.set_finetune_settings(sigma_cells=float(self.sigma_slider.value))

        @self.ft_steps.on_update
        def _(_) -> None:
            if not self._echo():
                self._guarded(lambda: st.set_finetune_settings(steps=int(self.ft_steps.value)))

        @self.ft_lr.on_update
        def _(_) -> None:
            if not self._echo():
                self._guarded(lambda: st.set_finetune_settings(lr=float(self.ft_lr.value)))

        @self.ft_button.on_click
        def _(_) -> None:
            self._guarded(lambda: self.services.finetune.start())

        @self.reset_button.on_click
        def _(_) -> None:
            st.reset_model()
            self.notify("Model reset", "Back to the weights loaded at start-up.", color="blue")

        @self.save_button.on_click
        def _(_) -> None:
            try:
                path = st.save_model_as(self.save_path.value)
            except SaveRefused as exc:
                self.model_line.content = f"**Save refused:** {exc}"
                self.notify("Save refused", str(exc), color="red")
                return
            self.model_line.content = f"Saved to `{path}`"
            self.notify("Saved", str(path), color="green")

    def _weight_callback(self, name: str, slider):
        def cb(_) -> None:
            if not self._echo():
                weight = slider_to_weight(float(slider.value))
                self._guarded(lambda: self.state.set_loss_weights({name: weight}))

        return cb

    def _guarded(self, fn: Callable[[], object]) -> None:
        try:
            fn()
        except (ValueError, JobConflict, LookupError) as exc:
            self.notify("Not done", str(exc), color="red")

    def notify(
        self, title: str, body: str, *, color: str | None = None, loading: bool = False
    ) -> None:
        for client in self.server.get_clients().values():
            client.add_notification(
                title,
                body,
                loading=loading,
                auto_close_seconds=None if loading else 5.0,
                color=color,
            )

    # -- state -> controls -------------------------------------------------------------------------
    def _set(self, handle, value) -> None:
        self._local.syncing = True
        try:
            handle.value = value
        finally:
            self._local.syncing = False

    @staticmethod
    def _frame_line(seq: str, frame: int, n: int) -> str:
        pair = f"pair ({frame - 1}, {frame})" if frame > 0 else "no pair (frame 0)"
        return f"sequence **{seq}** · frame **{frame}** of 0..{n - 1} · {pair}"

    def sync_current(self) -> None:
        cur = self.state.current
        n = len(self.state.sequence(cur.seq))
        if self.frame_slider.max != max(n - 1, 1):
            self.frame_slider.max = max(n - 1, 1)
        self._set(self.frame_slider, cur.frame)
        self._set(self.fps_slider, cur.fps)
        self.play_button.label = "Pause" if cur.playing else "Play"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE if cur.playing else viser.Icon.PLAYER_PLAY
        self.frame_info.content = self._frame_line(cur.seq, cur.frame, n)

    def sync_weights(self) -> None:
        weights = self.state.loss_weights()
        for name, slider in self.weight_sliders.items():
            self._set(slider, weight_to_slider(weights[name]))
        s = self.state.finetune_settings
        self._set(self.sigma_slider, s.sigma_cells)
        self._set(self.ft_steps, s.steps)
        self._set(self.ft_lr, s.lr)

    def sync_model(self) -> None:
        info = self.state.model_info()
        where = "untrained weights" if info.untrained else f"`{info.checkpoint_path}`"
        tuned = " (finetuned)" if info.finetuned else ""
        note = f"\n\n*{info.note}*" if info.note else ""
        self.model_line.content = f"model v{info.version}{tuned} from {where}, {info.parameters / 1e6:.2f} M parameters{note}"

    def set_busy(self, busy: bool) -> None:
        self.busy.visible = busy

    def scene_options(self) -> SceneOptions:
        return SceneOptions(
            point_colour=str(self.point_colour.value),
            ground_view=str(self.ground_view.value),
            show_arrows=bool(self.show_arrows.value),
            extract_levels=bool(self.extract_on.value),
            extract_depth=int(self.extract_depth.value),
            extract_flow=str(self.extract_flow.value),
            extract_cells=str(self.extract_cells.value),
        )

    def show_extraction(self, record: dict | None, *, error: str | None = None) -> None:
        """The Extraction panel's summary of one extraction (None: the panel is off)."""
        if error is not None:
            self.extract_info.content = f"**extraction not done:** {error}"
        elif record is not None:
            self.extract_info.content = extraction_markdown(record)

    def show_result(
        self,
        result: PairResult | None,
        thumbnails: dict[str, EncodedImage],
        *,
        reference_T: np.ndarray | None,
        model_version: int,
    ) -> None:
        """Numbers and view images of a pair; ``thumbnails``: an :class:`EncodedImage` per
        view (:func:`thumbnail`)."""
        if result is None:
            self.numbers.content = "*frame 0 has no previous frame, so no pair: step to frame 1*"
            return
        # Only what changes is assigned: every assignment to a viser handle costs ~0.1 ms of
        # type-hint casting, even when the value is the same.
        for name, handle in self.images.items():
            if name in thumbnails:
                if (
                    self._shown.get(name) is not thumbnails[name]
                ):  # memoised: same object, same pixels
                    show_encoded(handle, thumbnails[name])
                    self._shown[name] = thumbnails[name]
                if not handle.visible:
                    handle.visible = True
            elif handle.visible:
                handle.visible = False
        self.numbers.content = numbers_markdown(
            result, reference_T=reference_T, model_version=model_version
        )

    def show_job(self, job: FinetuneJob) -> None:
        self.ft_progress.visible = not job.finished
        self.ft_progress.value = float(100.0 * job.progress)
        self.ft_terms.content = job_markdown(job)
        if job.curve:
            steps = np.array([0.0] + [c["step"] for c in job.curve])
            totals = np.array(
                [(job.terms_before or {}).get("total", np.nan)]
                + [c.get("total", np.nan) for c in job.curve]
            )
            self.ft_curve.data = (steps, totals)


def thumbnail(rgb: np.ndarray) -> EncodedImage:
    """A coloured view (H, W, 3) uint8 shrunk for the GUI panel and encoded once (area
    averaging keeps thin structures visible; JPEG quality 75, viser's default)."""
    small = cv2.resize(rgb, (GUI_IMAGE_PX, GUI_IMAGE_PX), interpolation=cv2.INTER_AREA)
    return encode_jpeg(small, quality=75)


def _fmt(v) -> str:
    if v is None:
        return "—"
    v = float(v)
    if not np.isfinite(v):
        return str(v)
    return f"{v:.4g}"


def numbers_markdown(
    result: PairResult, *, reference_T: np.ndarray | None, model_version: int
) -> str:
    T = result.T_2_from_1
    lines = [
        f"**pair ({result.index_1}, {result.index_2})** · model v{model_version}",
        "",
        "| fitted T_2_from_1 | value |",
        "|---|---|",
        f"| yaw | {np.degrees(yaw_of(T)):.3f} deg |",
        f"| t | ({T[0, 3]:.3f}, {T[1, 3]:.3f}) m |",
    ]
    if reference_T is not None:
        lines += [
            f"| reference yaw | {np.degrees(yaw_of(reference_T)):.3f} deg |",
            f"| reference t | ({reference_T[0, 3]:.3f}, {reference_T[1, 3]:.3f}) m |",
        ]
    lines += ["", "| loss term | value |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in result.losses.items()]
    lines += ["", "| metric | value |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in result.metrics.items()]
    lines += ["", "| time | ms |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in result.timings_ms.items()]
    return "\n".join(lines)


def extraction_markdown(record: dict) -> str:
    """A table of the levels of :func:`flowcore.extract.report.extraction_record`."""
    lines = [
        "| level | colour | cells | yaw deg | t m | gt IoU |",
        "|---|---|---|---|---|---|",
    ]
    for lv in record["levels"]:
        m = lv["motion"]
        t = m["t_m"]
        lines.append(
            f"| {lv['level']} | `{lv['colour']}` | {lv['n_cells']} | {_fmt(m['yaw_deg'])} | "
            f"({_fmt(t[0])}, {_fmt(t[1])}) | {_fmt(lv['gt_iou'])} |"
        )
    if record.get("stop_reason"):
        lines += ["", f"*{record['stop_reason']}*"]
    return "\n".join(lines)


def job_markdown(job: FinetuneJob) -> str:
    head = f"**job {job.id}: {job.state}** · {job.steps_done}/{job.settings.steps} steps on pair ({job.frame - 1}, {job.frame})"
    if job.error:
        return f"{head}\n\n{job.error}"
    before, after = job.terms_before or {}, job.terms_after or {}
    names = list(dict.fromkeys([*before, *after]))
    lines = [head, "", "| term | before | after |", "|---|---|---|"]
    lines += [f"| {k} | {_fmt(before.get(k))} | {_fmt(after.get(k))} |" for k in names]
    if job.reason:
        lines += ["", f"*{job.reason}*"]
    return "\n".join(lines)


def point_legend_markdown() -> str:
    """The point colourings' legend (the page's "3D viewer colours" card says the same)."""
    legend = viewer_point_legend()
    motion = "; ".join(
        f"{c['label'].split(':')[0]} `{c['colour']}`" for c in legend["motion mask"]["classes"]
    )
    h = legend["height"]
    return (
        f"*motion mask*: {motion} (moving = mask < 0.5 at the point's cell). "
        f"*height*: turbo, {h['min']} to {h['max']} m lidar z"
    )
