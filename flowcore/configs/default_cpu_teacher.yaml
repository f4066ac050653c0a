# The default recipe (issue 16; beyond the paper): the width-0.5 network (width05) continued with the
# label-free teacher distilled into it (flowcore/teacher: KISS-ICP ego flow on static cells,
# one translation per moving cluster, a per-cell confidence), beside the paper's objective
# without the motion term (docs/results.md "The teacher"). Snapshots are chosen on twin 08;
# 09 and 10 are reported.
#   flowviz train --config default_cpu_teacher --out runs/teacher
name: default_cpu_teacher
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128, precompute_samples_per_pair: 4}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 2.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 6000, weight_decay: 0.0}
teacher: {enabled: true, weight: 1.0, margin_cells: 32, max_motion_disagreement_m: 0.25}  # labels: flowcore.teacher.TeacherConfig defaults
run: {seed: 3, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 250, init_checkpoint: width05, bf16: auto}
