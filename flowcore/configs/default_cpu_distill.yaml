# Transform-consistency distillation (not in the paper; flowcore/train/distill.py), as
# measured in docs/results.md. Not shipped: no snapshot beat the shipped checkpoint.
#   flowviz train --config default_cpu --out runs/default --stop-after 2525      # the teacher
#   flowviz train --config default_cpu_aug --out runs/default_aug --steps 4000   # the student's start
#   flowviz train --config default_cpu_distill --out runs/distill                 # this run
# The teacher is default_cpu's step-2525 network (the shipped one until 2026-12-13). It gives the
# flow of each pair as it is; the student sees the second scan turned by up to +-3 deg
# about the sensor, its grid moved by up to +-6 cells and two rectangles of it moved by up
# to +-8 cells each, and regresses the teacher's flow carried exactly through those
# motions, while the paper's objective keeps training on the same pair. Global
# augmentation is off so that the teacher sees pairs like its own training pairs.
# Measured starts that did NOT learn (docs/results.md): from the shipped weights (no flow
# across the rows after 250 steps) and from scratch (a constant flow after 550 steps).
name: default_cpu_distill
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 0.0, translation_m: 0.0, relative_rotation_deg: 3.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 2.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 2500, weight_decay: 0.0}
run: {seed: 2, log_every: 1, checkpoint_every: 25, num_threads: 2, keep_every: 250, init_checkpoint: runs/default_aug/step_004000.pt}
distill: {teacher: runs/default/checkpoint.pt, weight: 1.0, patches: 2, patch_rows: [12, 40], patch_cols: [8, 20], patch_shift_cells: 8, residual_max: 0.1}
