# default_cpu's network finetuned by transform-consistency distillation (not in the paper;
# flowcore/train/distill.py):
#   flowviz train --config default_cpu --out runs/default --stop-after 2525      # the teacher
#   flowviz train --config default_cpu_distill --out runs/distill \
#       --init runs/default/checkpoint.pt                                        # this run
# (with the teacher's path below pointing at that step-2525 checkpoint; the shipped
# step-2525 file, sha c9ca9e7b..., is the same network).
# The teacher (the frozen step-2525 network) gives the flow of each pair as it is; the
# student sees the second scan turned by up to +-3 deg about the sensor, its grid moved by
# up to +-6 cells and two rectangles of it moved by up to +-8 cells each, and regresses the
# teacher's flow carried exactly through those motions, while the paper's objective keeps
# training on the same pair. So it learns the rotation and the independently moving
# objects that twin driving rarely shows, from its own flow, without ground truth.
name: default_cpu_distill
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 0.0, translation_m: 0.0, relative_rotation_deg: 3.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 2.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 3000, weight_decay: 0.0}
run: {seed: 2, log_every: 1, checkpoint_every: 25, num_threads: 2, keep_every: 250, init_checkpoint: default}
distill: {teacher: runs/default/checkpoint.pt, weight: 1.0, patches: 2, patch_rows: [12, 40], patch_cols: [8, 20], patch_shift_cells: 8, residual_max: 0.1}
