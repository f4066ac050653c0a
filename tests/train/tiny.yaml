# A tiny configuration for tests: quarter width, reduced field, a 19.2 m grid (128 cells).
name: tiny
model: {width_mult: 0.25, reduced_field: true}
grid: {extent_m: 19.2, cell_m: 0.15}
data: {twin_sequences: [], frames_per_sequence: 6}
schedule: {batch_size: 2, lr: 1.0e-4}
run: {checkpoint_every: 2, num_threads: 1}
