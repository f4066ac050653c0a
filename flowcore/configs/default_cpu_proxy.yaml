# default_cpu_aug with a proxy warm start (not in the paper; flowcore/losses/proxy.py):
#   flowviz train --config default_cpu_proxy --out runs/default_proxy
# The first 1200 steps regress OpenCV Farneback's forward-backward consistent flow of the
# same augmented window (the classical baseline with the best rotation on twin 09, no
# ground truth), at Adam 3e-4; the paper's objective (as default_cpu_aug) takes over for
# the remaining 2300 steps. Cosine correlation (model.corr_normalise): at Adam 1e-3 with
# FlowNetC's raw correlation the features collapsed (correlation spread 0.025 -> 0.0005
# in 750 steps) and the proxy error hardly fell (4.35 -> 3.95 cells). Trained from scratch, the paper's objective alone gave a flow
# whose fitted yaw was 0.14-0.85 x the true one after 2500-3600 steps (docs/results.md).
name: default_cpu_proxy
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false, corr_normalise: true}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 3.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 3500, weight_decay: 0.0}
run: {seed: 1, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 250}
proxy: {method: farneback, steps: 1200, lr: 3.0e-4, margin_cells: 24}
