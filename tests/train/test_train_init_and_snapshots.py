"""``--init`` starts from given weights, ``run.keep_every`` keeps snapshots, the relative
rotation turns only the second scan, and window-trained checkpoints infer on tiles."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from toy_sequence import ToySequence

from flowcore.model import build_model
from flowcore.model.surgery import narrow_correlation
from flowcore.train.augment import sample_augmentation
from flowcore.train.checkpoint import CheckpointError, load_checkpoint, load_model
from flowcore.train.config import AugmentConfig, load_train_config
from flowcore.train.data import PairSource
from flowcore.train.loop import parameter_sha256, train

TINY = Path(__file__).with_name("tiny.yaml")


def _source(config):
    return PairSource(config.data, config.grid, augment=config.augment, sequences=[ToySequence(6)])


@pytest.fixture(scope="module")
def config():
    return load_train_config(TINY)


def test_init_checkpoint_is_the_starting_point_and_keep_every_keeps_snapshots(tmp_path, config):
    first = train(config, tmp_path / "a", steps=2, progress=False, source=_source(config))
    init_path = first.final_checkpoint
    init_model, _ = load_model(init_path)
    cfg = dataclasses.replace(
        config,
        run=dataclasses.replace(config.run, init_checkpoint=str(init_path), keep_every=1),
    )
    second = train(cfg, tmp_path / "b", steps=2, progress=False, source=_source(cfg))
    assert second.initial_params_sha256 == parameter_sha256(init_model)
    assert second.final_params_sha256 != second.initial_params_sha256
    snaps = sorted(p.name for p in (tmp_path / "b").glob("step_*.pt"))
    assert snaps == ["step_000001.pt", "step_000002.pt"]
    assert load_checkpoint(tmp_path / "b" / "step_000002.pt").extra["step"] == 2


def test_init_checkpoint_for_another_model_is_refused(tmp_path, config):
    # narrower than the run's network (0.125 < 0.25): the missing channels have no weights
    other = dataclasses.replace(config, model=dataclasses.replace(config.model, width_mult=0.125))
    run = train(other, tmp_path / "a", steps=1, progress=False, source=_source(other))
    cfg = dataclasses.replace(
        config, run=dataclasses.replace(config.run, init_checkpoint=str(run.final_checkpoint))
    )
    with pytest.raises(CheckpointError, match="another model configuration"):
        train(cfg, tmp_path / "b", steps=1, progress=False, source=_source(cfg))


def test_cli_init_refuses_a_missing_file(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flowcore.cli",
            "train",
            "--config",
            str(TINY),
            "--out",
            str(tmp_path / "r"),
            "--init",
            str(tmp_path / "nope.pt"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "nope.pt" in r.stderr and "does not exist" in r.stderr


def test_relative_rotation_turns_only_the_second_scan():
    rng = np.random.default_rng(0)
    cfg = AugmentConfig(
        enabled=True, rotation_deg=0.0, translation_m=0.0, relative_rotation_deg=2.0
    )
    draws = [sample_augmentation(rng, cfg, cell_m=0.15) for _ in range(200)]
    rel = np.degrees([d.relative_yaw_rad for d in draws])
    assert all(d.yaw_rad == 0 for d in draws) and np.abs(rel).max() <= 2.0 and rel.std() > 0.8
    # off: the same draws as a config without the field
    a = sample_augmentation(np.random.default_rng(5), AugmentConfig(), cell_m=0.15)
    b = sample_augmentation(
        np.random.default_rng(5), AugmentConfig(relative_rotation_deg=0.0), cell_m=0.15
    )
    assert a == b and a.relative_yaw_rad == 0.0
    with pytest.raises(ValueError, match="relative_rotation_deg"):
        AugmentConfig(relative_rotation_deg=-1.0)


def test_relative_rotation_changes_frame_two_only(config):
    from flowcore.train.augment import PairAugmentation

    src = _source(config)
    plain = src.sample(0, PairAugmentation())
    turned = src.sample(0, PairAugmentation(relative_yaw_rad=np.deg2rad(5.0)))
    assert np.array_equal(plain[0], turned[0])
    assert not np.array_equal(plain[1], turned[1])


def test_checkpoint_trained_on_windows_infers_on_tiles(tmp_path, config):
    from flowcore.pipeline import FlowPipeline

    cfg = dataclasses.replace(config, data=dataclasses.replace(config.data, crop_cells=48))
    src = PairSource(cfg.data, cfg.grid, augment=cfg.augment, sequences=[ToySequence(6)])
    run = train(cfg, tmp_path, steps=1, progress=False, source=src)
    pipe = FlowPipeline.from_checkpoint(run.final_checkpoint)
    assert pipe.tile_cells == 64  # 48 + 16, a multiple of the stride 32
    whole = FlowPipeline.from_checkpoint(run.final_checkpoint, tile_cells=None)
    x1, x2 = torch.rand(1, 5, 128, 128), torch.rand(1, 5, 128, 128)
    fw_t, _ = pipe.infer(x1, x2)
    fw_w, _ = whole.infer(x1, x2)
    assert fw_t.shape == fw_w.shape == (1, 2, 128, 128) and torch.isfinite(fw_t).all()


def _run_started_from_another_window(tmp_path, config, start_md: int, run_md: int):
    """One step at ``start_md``, then one step of a ``run_md`` run initialised from it:
    (the start network, the second run's result, its model config)."""
    start_cfg = dataclasses.replace(config.model, max_displacement=start_md)
    run_cfg = dataclasses.replace(config.model, max_displacement=run_md)
    first = dataclasses.replace(config, model=start_cfg)
    run = train(first, tmp_path / "a", steps=1, progress=False, source=_source(first))
    cfg = dataclasses.replace(
        config,
        model=run_cfg,
        run=dataclasses.replace(config.run, init_checkpoint=str(run.final_checkpoint)),
    )
    second = train(cfg, tmp_path / "b", steps=1, progress=False, source=_source(cfg))
    start, _ = load_model(run.final_checkpoint)
    return start, second, start_cfg, run_cfg


@pytest.mark.parametrize("start_md, run_md", [(8, 4), (4, 8)], ids=["narrowed", "widened"])
def test_init_checkpoint_with_another_correlation_window(tmp_path, config, start_md, run_md):
    """A +-8 start for a +-4 run keeps its displacements' weights; a +-4 start for a +-8
    run gets zero weights on the added ones, and so the same flow."""
    from flowcore.model.surgery import widen_correlation

    start, second, start_cfg, run_cfg = _run_started_from_another_window(
        tmp_path, config, start_md, run_md
    )
    change = narrow_correlation if run_md < start_md else widen_correlation
    expected = build_model(run_cfg)
    expected.load_state_dict(change(start.state_dict(), start_cfg, run_cfg))
    assert second.initial_params_sha256 == parameter_sha256(expected)
    assert load_checkpoint(second.final_checkpoint).model_config == run_cfg
    if run_md > start_md:
        x1, x2 = torch.rand(1, 5, 64, 64), torch.rand(1, 5, 64, 64)
        with torch.no_grad():
            torch.testing.assert_close(
                expected.eval()(x1, x2)[0], start.eval()(x1, x2)[0], atol=1e-4, rtol=1e-4
            )


def test_the_shipped_width05_network_starts_the_recipes_of_the_wider_window():
    """The shipped width-0.5 checkpoint (width05) is +-4; the recipes written for
    FlowNetC's +-20 (and `flowviz bench train`, which runs one) start from it widened."""
    from flowcore.model.surgery import CONV3_1_WEIGHT, kept_displacement_channels
    from flowcore.train.config import shipped_config_path
    from flowcore.train.default import named_checkpoint_path
    from flowcore.train.loop import init_state

    shipped = load_checkpoint(named_checkpoint_path("width05"))
    recipe = load_train_config(shipped_config_path("default_cpu_teacher_160_search")).model
    assert recipe.max_displacement > shipped.model_config.max_displacement
    state = init_state("width05", recipe)
    build_model(recipe).load_state_dict(state)  # every tensor fits the wider network
    kept = kept_displacement_channels(recipe, shipped.model_config)
    added = torch.ones(state[CONV3_1_WEIGHT].shape[1], dtype=torch.bool)
    redirection = state[CONV3_1_WEIGHT].shape[1] - recipe.corr_channels
    added[[redirection + k for k in kept]] = False
    added[:redirection] = False
    assert not state[CONV3_1_WEIGHT][:, added].any()  # the added displacements read nothing


def test_every_shipped_recipe_starts_from_and_copies_networks_that_fit_it():
    """Each shipped training config that names a shipped network (run.init_checkpoint,
    mimic.network, distill.teacher: "default", "width05") gets one that its model can
    start from, cut or widened, and a frozen network that loads. The served network is
    the width-0.25 student, so a width-0.5 recipe naming "default" would be refused."""
    from flowcore.paths import PACKAGE_DIR
    from flowcore.train.default import SHIPPED_NETWORKS, named_checkpoint_path
    from flowcore.train.loop import init_state

    checked = 0
    for path in sorted((PACKAGE_DIR / "configs").glob("*.yaml")):
        if path.stem.startswith("camera"):
            continue
        cfg = load_train_config(path)
        if cfg.run.init_checkpoint in SHIPPED_NETWORKS:
            build_model(cfg.model).load_state_dict(init_state(cfg.run.init_checkpoint, cfg.model))
            checked += 1
        for frozen in (cfg.mimic.network, cfg.distill.teacher):
            if frozen in SHIPPED_NETWORKS:
                load_model(named_checkpoint_path(frozen))
                checked += 1
    assert checked >= 8  # the five teacher recipes' starts, the students' start and copy


def test_init_checkpoint_of_a_wider_network_is_cut_down(tmp_path, config):
    from flowcore.model.surgery import narrow_width

    wide_cfg = dataclasses.replace(config.model, width_mult=0.5)
    wide = dataclasses.replace(config, model=wide_cfg)
    run = train(wide, tmp_path / "a", steps=1, progress=False, source=_source(wide))
    cfg = dataclasses.replace(
        config, run=dataclasses.replace(config.run, init_checkpoint=str(run.final_checkpoint))
    )
    second = train(cfg, tmp_path / "b", steps=1, progress=False, source=_source(cfg))
    start, _ = load_model(run.final_checkpoint)
    cut = build_model(config.model)
    cut.load_state_dict(narrow_width(start.state_dict(), wide_cfg, config.model))
    assert second.initial_params_sha256 == parameter_sha256(cut)


def test_a_crafted_wide_checkpoint_is_refused_with_a_clear_error(tmp_path, config):
    from flowcore.train.loop import init_state

    wide_cfg = dataclasses.replace(config.model, width_mult=0.5)
    model = build_model(wide_cfg)
    state = model.state_dict()
    state["feature_encoder.layers.conv2.0.weight"] = torch.zeros(3, 1, 1, 1)  # not its shape
    path = tmp_path / "crafted.pt"
    torch.save(
        {
            "format": "flowviz-checkpoint-v1",
            "model_config": dataclasses.asdict(wide_cfg),
            "model_state": state,
        },
        path,
    )
    with pytest.raises(CheckpointError, match="crafted.pt"):
        init_state(str(path), config.model)


def test_the_shipped_networks_load_by_name_and_a_file_of_that_name_comes_first(
    tmp_path, monkeypatch
):
    """`--checkpoint width05` (eval, extract, serve) loads the width-0.5 network shipped
    until 2026-12-24; the served default is the width-0.25 student on 160-cell tiles. A
    file called "width05" in the working directory is taken as the file it is."""
    from flowcore.pipeline import FlowPipeline
    from flowcore.train.checkpoint import save_checkpoint

    served, previous = FlowPipeline.from_checkpoint(None), FlowPipeline.from_checkpoint("width05")
    assert served.model_config.width_mult == 0.25 and served.tile_cells == 160
    assert previous.model_config.width_mult == 0.5
    assert previous.model_config.max_displacement == served.model_config.max_displacement == 4
    cfg = dataclasses.replace(served.model_config, width_mult=0.125)
    save_checkpoint(tmp_path / "width05", build_model(cfg), cfg)
    monkeypatch.chdir(tmp_path)
    assert FlowPipeline.from_checkpoint("width05").model_config.width_mult == 0.125
    with pytest.raises(CheckpointError, match="does not exist"):
        FlowPipeline.from_checkpoint("width06")
