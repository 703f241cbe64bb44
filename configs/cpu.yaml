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
  # The near-miss and test-like ray kinds (docs/ddf-rays.md; `ddfho rays DIR` adds them to a
  # dataset): points F@5mm 0.349 -> 0.371 on val in the 1,000-step A/B (docs/BENCHMARKS.md)
  ray_mix: {uniform: 0.05, aimed: 0.1, tangent: 0.15, sphere_aimed: 0.15, near_miss: 0.2, offset_aimed: 0.15, test_like: 0.2}
train:
  batch_size: 8   # 16 x 512 rays scored the same at equal wall time (A/B)
  lr: 3.0e-4      # constant: cosine decay lost to it at 1,000 steps (A/B)
  # weight average, exported when it scores better on val (+0.007 F@5mm at 1,000 steps with
  # decay 0.995; 0.999 keeps a ~1,000-step window for runs of tens of thousands of steps)
  ema_decay: 0.999
  compile: true   # torch.compile the per-ray geometry: same values, step 3.1-3.2x the pre-wave-2 code's
  epochs: 20
  checkpoint_every: 200
  validate_every: 500
  val_samples: 32
  num_workers: 1
  amp: false
