# Seconds-scale config for tests and smoke runs: tiny model, 64x64 crops, 1K rays.
name: test
model:
  kind: ddf
  encoder: resnet18
  pyramid_levels: 3
  feature_dim: 32
  mlp_width: 64
  pe_freqs_origin: 6
  pe_freqs_dir: 3
  rfa_points: 4
data:
  image_size: 64
  rays_per_object: 1024
  sym_pairs_per_object: 128
  crop_jitter: 0.0
  color_jitter: 0.0
train:
  batch_size: 4
  lr: 1.0e-3
  epochs: 1000
  max_steps: 20
  checkpoint_every: 10
  validate_every: 10
  val_samples: 4
  num_workers: 0
  amp: false
