# The default recipe with augmentation that makes the flow isotropic, sized for a 2-core CPU:
#   flowviz train --config default_cpu_aug --out runs/default_aug --steps 4000
# default_cpu trains on twin 00-07 as they drive: every pair moves along the rows, and the
# network it gives never learned flow across them (a pure 5-cell shift across the rows
# gets no flow at all; docs/results.md). Finetuning that network with augmentation did
# not change it in 1500 steps. Trained from scratch with the paper's augmentation (the
# same +-10 deg rotation and +-3.5 m shift of both scans) plus a relative rotation (+-2
# deg) and a relative shift (+-6 cells per axis) of the second scan only, the network
# answers shifts in both directions after 500 steps. Otherwise as default_cpu; snapshots
# every 250 steps (run.keep_every) for choosing one by validation on twin 09.
name: default_cpu_aug
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 3.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 1200, weight_decay: 0.0}
run: {seed: 1, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 250}
