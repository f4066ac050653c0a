# The shipped default checkpoint's recipe, sized for a 2-core CPU: Table I's id4 design
# (blur + motion/spatial consistency + reduced receptive field) at half width, trained on
# random 128 x 128 windows (19.2 m) of the 60 m grid (the network is fully
# convolutional and runs on the full 60 m grid at inference), with the paper's schedule
# replaced by a constant learning rate, raised for the short budget (halving it as the
# paper does, compressed onto a CPU step budget, slowed the already slow start).
# Measured choices (docs/losses.md): data-led loss weights, occlusion masking off, no
# weight decay; constant blur and no augmentation, because with the paper's annealed blur
# and +-10 deg / +-3.5 m augmentation the network had not left zero flow after 300 steps.
name: default_cpu
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: false, rotation_deg: 10.0, translation_m: 3.5}
schedule: {batch_size: 4, lr: 3.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 4000, weight_decay: 0.0}
run: {seed: 0, log_every: 1, checkpoint_every: 25, num_threads: 1}
