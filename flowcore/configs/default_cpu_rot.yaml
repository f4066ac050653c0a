# Stage 2 of the shipped default checkpoint: continues stage 1 (default_cpu, step 2525)
#   flowviz train --config default_cpu_rot --init runs/default/step_002525.pt --out runs/default_rot
# Stage 1 learned to shrink rotation (yaw fitted to its flow = 0.17 x the true yaw on
# twin 09), because twin 00-07 drive mostly straight and its windows had no augmentation.
# This stage turns on the paper's augmentation (+-10 deg, +-3.5 m, the same for both
# scans) and adds a relative rotation of the second scan (+-2 deg), at a lower learning
# rate of stage 1 (3e-4; at 1e-4 the response to a pure shift across the rows had not
# appeared after 250 steps) that halves over the last 40 % of the steps. Snapshots every 250 steps are
# compared on twin 09 (docs/results.md) to pick the shipped one.
name: default_cpu_rot
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 3.0e-04, lr_constant_epochs: 31, lr_halve_every_epochs: 10, epochs: 52, max_steps: 1200, weight_decay: 0.0}
run: {seed: 1, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 250}
