# A smaller DDF-HO that trains on 2 CPU cores (ResNet18, 4 pyramid levels, 128x128
# crops): 3.48M parameters (the SDF baseline, `--set model.kind=sdf`, 3.38M).
# The rays, not the image, set a step's cost (docs/BENCHMARKS.md, bench/train_step.py:
# 1.5 s at 1024 rays per object against 5.3 s at 4096 on a loaded 2-core machine), so
# it takes many cheap steps: 1024 rays + 256 mirrored pairs per object, and for the
# SDF baseline the same number of query points (1536) per object.
name: cpu
model:
  kind: ddf
  encoder: resnet18
  pyramid_levels: 4
  feature_dim: 128
  mlp_width: 256
  pe_freqs_origin: 8
  pe_freqs_dir: 4
  sdf_points_per_object: 1536
  # RFA samples the ray's chord through the domain ball, clipped to the crop (issue 17; the shipped
  # default model predates it and keeps the fixed segment, recorded in its checkpoint)
  rfa_segment: chord
data:
  image_size: 128
  rays_per_object: 1024
  sym_pairs_per_object: 256
train:
  batch_size: 8
  lr: 3.0e-4
  epochs: 20
  checkpoint_every: 200
  validate_every: 500
  val_samples: 32
  num_workers: 1
  amp: false
