"""The label-free teacher of the default recipe (issue 16): lidar odometry for the static
world, one rigid translation per moving cluster, a per-cell confidence.

- :mod:`flowcore.teacher.flow`: the labels of one grid pair (pure numpy);
- :mod:`flowcore.teacher.odometry`: KISS-ICP poses, cached;
- :func:`teacher_flow_fn`: the teacher as a flow method of :class:`flowcore.pipeline.FlowPipeline`
  (the ``teacher`` row of ``flowviz eval``, with :data:`SEARCH_LABELS` the
  ``teacher_search`` row).
"""

from __future__ import annotations

import numpy as np
import torch

from flowcore.teacher.flow import TeacherConfig, TeacherLabels, teacher_flow

__all__ = ["SEARCH_LABELS", "TeacherConfig", "TeacherLabels", "teacher_flow", "teacher_flow_fn"]

# The labels of default_cpu_teacher_160_search (t8, docs/teacher.md): each mover registered on
# its own (flowcore.teacher.register), grown by 3 cells and by the small object it lies on.
SEARCH_LABELS = TeacherConfig(mover_flow="search", claim_objects=True, grow_cells=3)


def pair_teacher(image_1, image_2, T_2_from_1, spec, config: TeacherConfig = TeacherConfig()):
    """Both directions' :class:`TeacherLabels` of two full grids' (H, W) uint8 max-height
    images, for the ego motion T_2_from_1 (4, 4)."""
    from flowcore.eval.baselines import dis_u8
    from flowcore.grid.gt import ego_flow_cells

    dis_fw = dis_u8(image_1, image_2).transpose(2, 0, 1)
    dis_bw = dis_u8(image_2, image_1).transpose(2, 0, 1)
    ego_fw = ego_flow_cells(T_2_from_1, spec)
    ego_bw = ego_flow_cells(np.linalg.inv(T_2_from_1), spec)
    fw = teacher_flow(image_1, image_2, ego_fw, dis_fw, dis_bw, config)
    bw = teacher_flow(image_2, image_1, ego_bw, dis_bw, dis_fw, config)
    return fw, bw


def teacher_flow_fn(seq, frames: range, config: TeacherConfig = TeacherConfig()):
    """A :data:`flowcore.pipeline.FlowFn` giving the teacher's flow for pairs of ``frames``
    of ``seq`` (KISS-ICP registered over ``frames`` once, up front)."""
    from flowcore.eval.baselines import layer_image_u8
    from flowcore.teacher.odometry import kiss_icp_poses

    poses = kiss_icp_poses(seq, range(frames.start, frames.stop))

    def flow_fn(inputs):
        i, j = inputs.frame_1.index - frames.start, inputs.frame_2.index - frames.start
        T = np.linalg.inv(poses[j]) @ poses[i]
        fw, bw = pair_teacher(
            layer_image_u8(inputs.grid_1), layer_image_u8(inputs.grid_2), T, inputs.spec, config
        )
        return torch.from_numpy(fw.flow)[None], torch.from_numpy(bw.flow)[None]

    return flow_fn
