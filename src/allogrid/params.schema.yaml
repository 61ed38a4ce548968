# JSON schema (draft 2020-12, written as YAML) of params.yaml. One block per section;
# additionalProperties: false everywhere, so a misspelt key fails with its name.
$schema: https://json-schema.org/draft/2020-12/schema
type: object
additionalProperties: false
required: [dataset, synth, download, sequence, grids, models, train, evaluate, report]
$defs:
  posint: {type: integer, minimum: 1}
  nonnegint: {type: integer, minimum: 0}
  posnum: {type: number, exclusiveMinimum: 0}
  prob: {type: number, minimum: 0, maximum: 1}
  sha256: {type: [string, "null"], pattern: "^[0-9a-f]{64}$"}
properties:
  dataset:
    type: object
    additionalProperties: false
    required: [source, version, root]
    properties:
      source: {enum: [synth, nuscenes]}
      version: {type: string, pattern: "^v1\\.0-[a-z]+$"}
      root: {type: string, minLength: 1}
      test_version: {type: [string, "null"], pattern: "^v1\\.0-[a-z]+$"}
      max_scenes: {anyOf: [{type: "null"}, {$ref: "#/$defs/posint"}]}
      split: {enum: [official, location]}
      test_locations: {type: array, items: {type: string, minLength: 1}, uniqueItems: true}
  synth:
    type: object
    additionalProperties: false
    required: [seed, scenes_train, scenes_test, duration_s, world_size_m, agent_density,
               vehicles_per_km, pedestrians_per_km, crossing_prob, block_min_m, block_max_m, roundabout_fraction,
               yard_fraction, parked_fraction, pole_spacing_m, ego_speed_mps, ego_stop_s,
               annotation_range_m, truth_resolution_m, lidar_beams, lidar_elevation_max_deg,
               lidar_elevation_min_deg, lidar_azimuths, lidar_max_range_m, lidar_range_noise_m,
               lidar_dropout]
    properties:
      seed: {$ref: "#/$defs/nonnegint"}
      scenes_train: {$ref: "#/$defs/posint"}
      scenes_test: {$ref: "#/$defs/posint"}
      duration_s: {type: number, minimum: 1}
      world_size_m: {type: number, minimum: 100}
      agent_density: {type: number, minimum: 0}
      vehicles_per_km: {type: number, minimum: 0}
      pedestrians_per_km: {type: number, minimum: 0}
      crossing_prob: {$ref: "#/$defs/prob"}
      block_min_m: {type: number, minimum: 40}
      block_max_m: {type: number, minimum: 40}
      roundabout_fraction: {$ref: "#/$defs/prob"}
      yard_fraction: {$ref: "#/$defs/prob"}
      parked_fraction: {$ref: "#/$defs/prob"}
      pole_spacing_m: {type: number, minimum: 2}
      ego_speed_mps: {type: number, exclusiveMinimum: 0, maximum: 30}
      ego_stop_s: {type: number, minimum: 0}
      annotation_range_m: {$ref: "#/$defs/posnum"}
      truth_resolution_m: {type: number, minimum: 0.05}
      lidar_beams: {$ref: "#/$defs/posint"}
      lidar_elevation_max_deg: {type: number, minimum: -89, maximum: 89}
      lidar_elevation_min_deg: {type: number, minimum: -89, maximum: 89}
      lidar_azimuths: {type: integer, minimum: 8}
      lidar_max_range_m: {$ref: "#/$defs/posnum"}
      lidar_range_noise_m: {type: number, minimum: 0}
      lidar_dropout: {type: number, minimum: 0, maximum: 0.99}
  download:
    type: object
    additionalProperties: false
    required: [mini_url, mini_sha256, archives, min_free_gb, keep_archives, retries, timeout_s]
    properties:
      mini_url: {type: string}
      mini_sha256: {$ref: "#/$defs/sha256"}
      archives:
        type: array
        items:
          type: object
          additionalProperties: false
          # exactly one source per archive
          oneOf: [{required: [url]}, {required: [path]}]
          properties:
            url: {type: string, pattern: "^(https?|file):"}
            path: {type: string, minLength: 1}
            sha256: {$ref: "#/$defs/sha256"}
            size: {type: [integer, "null"], minimum: 1}
      min_free_gb: {type: number, minimum: 0}
      keep_archives: {type: boolean}
      retries: {$ref: "#/$defs/nonnegint"}
      timeout_s: {$ref: "#/$defs/posnum"}
  sequence:
    type: object
    additionalProperties: false
    required: [frames_in, frames_out, dt_s, per_scene, warmup_s, window_stride]
    properties:
      frames_in: {$ref: "#/$defs/posint"}
      frames_out: {$ref: "#/$defs/posint"}
      dt_s: {$ref: "#/$defs/posnum"}
      per_scene: {$ref: "#/$defs/posint"}
      warmup_s: {type: number, minimum: 0}
      window_stride: {$ref: "#/$defs/posint"}
  grids:
    type: object
    additionalProperties: false
    required: [size_m, resolution_m, allo_behind_m, allo_ahead_m, filter_size_m, device, seed, backend, ground, sensor, filter, accuracy]
    properties:
      size_m: {$ref: "#/$defs/posnum"}
      resolution_m: {$ref: "#/$defs/posnum"}
      allo_behind_m: {type: number, minimum: 0}
      allo_ahead_m: {$ref: "#/$defs/posnum"}
      filter_size_m: {$ref: "#/$defs/posnum"}
      device: {enum: [auto, cpu, cuda]}
      seed: {$ref: "#/$defs/nonnegint"}
      backend: {enum: [auto, torch, numba]}
      ground:
        type: object
        additionalProperties: false
        # every key: the filter's dataclasses have no defaults of their own (params.yaml is the one source)
        required: [sector_deg, bin_m, max_slope, obstacle_min_m, obstacle_max_m, ego_ground_z_m, ego_box_m]
        properties:
          sector_deg: {type: number, exclusiveMinimum: 0, maximum: 90}
          bin_m: {$ref: "#/$defs/posnum"}
          max_slope: {type: number, minimum: 0, maximum: 1}
          obstacle_min_m: {type: number, minimum: 0}
          obstacle_max_m: {$ref: "#/$defs/posnum"}
          ego_ground_z_m: {type: number}
          ego_box_m: {type: array, items: {type: number}, minItems: 4, maxItems: 4}
      sensor:
        type: object
        additionalProperties: false
        # every key: the filter's dataclasses have no defaults of their own (params.yaml is the one source)
        required: [max_range_m, azimuth_bins, occ_mass, free_mass, hit_guard_cells]
        properties:
          max_range_m: {$ref: "#/$defs/posnum"}
          azimuth_bins: {type: integer, minimum: 8}
          occ_mass: {$ref: "#/$defs/prob"}
          free_mass: {$ref: "#/$defs/prob"}
          hit_guard_cells: {$ref: "#/$defs/nonnegint"}
      filter:
        type: object
        additionalProperties: false
        # every key: the filter's dataclasses have no defaults of their own (params.yaml is the one source)
        required: [particles, birth_particles, survival, birth_prior, birth_from_unknown, birth_from_free, static_keep, free_keep, max_dynamic, position_noise_m, velocity_noise_mps, silent_noise_scale, confirmed_noise_scale, birth_speed_mps, birth_velocity_share, birth_velocity_noise_mps, birth_velocity_radius_m, max_speed_mps, evidence_min_mass, velocity_min_age, streak_bonus, streak_holds_unobserved, motion_transfer, motion_min_speed_mps, motion_min_mass, motion_mahalanobis]
        properties:
          particles: {$ref: "#/$defs/posint"}
          birth_particles: {type: number, minimum: 0, maximum: 1}
          survival: {$ref: "#/$defs/prob"}
          birth_prior: {$ref: "#/$defs/posnum"}
          birth_from_unknown: {$ref: "#/$defs/prob"}
          birth_from_free: {$ref: "#/$defs/prob"}
          static_keep: {$ref: "#/$defs/prob"}
          free_keep: {$ref: "#/$defs/prob"}
          max_dynamic: {type: number, exclusiveMinimum: 0, maximum: 1}
          position_noise_m: {type: number, minimum: 0}
          velocity_noise_mps: {type: number, minimum: 0}
          silent_noise_scale: {type: number, minimum: 0}
          confirmed_noise_scale: {type: number, minimum: 0}
          birth_speed_mps: {type: number, minimum: 0}
          birth_velocity_share: {$ref: "#/$defs/prob"}
          birth_velocity_noise_mps: {type: number, minimum: 0}
          birth_velocity_radius_m: {type: number, minimum: 0}
          max_speed_mps: {$ref: "#/$defs/posnum"}
          evidence_min_mass: {$ref: "#/$defs/prob"}
          velocity_min_age: {$ref: "#/$defs/nonnegint"}
          streak_bonus: {type: number, minimum: 0}
          streak_holds_unobserved: {type: boolean}
          motion_transfer: {$ref: "#/$defs/prob"}
          motion_min_speed_mps: {type: number, minimum: 0}
          motion_min_mass: {$ref: "#/$defs/prob"}
          motion_mahalanobis: {type: number, minimum: 0}
      accuracy:
        type: object
        additionalProperties: false
        # every key: the filter's dataclasses have no defaults of their own (params.yaml is the one source)
        required: [moving_speed_mps, seen_for_s, persistence_min_seen_s]
        properties:
          moving_speed_mps: {type: number, minimum: 0}
          seen_for_s: {type: number, minimum: 0}
          persistence_min_seen_s: {type: number, minimum: 0}
  models:
    type: object
    # known networks are checked key by key; a new network's block only needs the common
    # keys below (its constructor rejects the rest) until it gets its own entry
    required: [head]
    properties:
      # the output head of every network, in both frames (allogrid.models.registry.head_config)
      head:
        type: object
        additionalProperties: false
        required: [residual, residual_base, hold_static]
        properties:
          residual: {type: boolean}
          residual_base: {enum: [fed, extrapolation]}
          hold_static: {type: boolean}
      prednet:
        type: object
        additionalProperties: false
        required: [input_size, channels, lr, batch_size, alpha, beta]
        properties:
          input_size: {type: integer, minimum: 8}
          channels: {type: array, items: {$ref: "#/$defs/posint"}, minItems: 1}
          kernel: {type: integer, minimum: 1, maximum: 9}
          lr: {$ref: "#/$defs/posnum"}
          batch_size: {$ref: "#/$defs/posint"}
          epochs: {type: [integer, "null"], minimum: 1}  # null: train.epochs
          keep: {enum: [last, best_val]}
          alpha: {type: number, minimum: 0}
          beta: {type: number, minimum: 0}
          extrapolate: {type: boolean}
          loss: {enum: [l1, l2]}
          output: {enum: [linear, sigmoid, satlu]}
          dynamic_weight: {$ref: "#/$defs/posnum"}
      predrnn:
        type: object
        additionalProperties: false
        required: [input_size, layers, hidden, patch, lr, batch_size, alpha, beta]
        properties:
          input_size: {type: integer, minimum: 8}
          layers: {$ref: "#/$defs/posint"}
          hidden: {$ref: "#/$defs/posint"}
          patch: {$ref: "#/$defs/posint"}
          kernel: {type: integer, minimum: 1, maximum: 9}
          layer_norm: {type: boolean}
          lr: {$ref: "#/$defs/posnum"}
          batch_size: {$ref: "#/$defs/posint"}
          epochs: {type: [integer, "null"], minimum: 1}  # null: train.epochs
          keep: {enum: [last, best_val]}
          alpha: {type: number, minimum: 0}
          beta: {type: number, minimum: 0}
          decouple_beta: {type: number, minimum: 0}
          rss: {type: boolean}
          rss_start: {$ref: "#/$defs/prob"}
          rss_end: {$ref: "#/$defs/prob"}
          rss_exp: {$ref: "#/$defs/posnum"}
          dynamic_weight: {$ref: "#/$defs/posnum"}
      lmc:
        type: object
        additionalProperties: false
        required: [input_size, layers, hidden, slots, lr, batch_size, alpha, beta]
        properties:
          input_size: {type: integer, minimum: 16, multipleOf: 16}
          layers: {$ref: "#/$defs/posint"}
          hidden: {$ref: "#/$defs/posint"}
          encoder_width: {$ref: "#/$defs/posint"}
          motion_width: {$ref: "#/$defs/posint"}
          slots: {$ref: "#/$defs/posint"}
          lr: {$ref: "#/$defs/posnum"}
          batch_size: {$ref: "#/$defs/posint"}
          epochs: {type: [integer, "null"], minimum: 1}  # null: train.epochs
          keep: {enum: [last, best_val]}
          alpha: {type: number, minimum: 0}
          beta: {type: number, minimum: 0}
          long_len: {type: integer, minimum: 3}
          l1_weight: {type: number, minimum: 0}
          dynamic_weight: {$ref: "#/$defs/posnum"}
    additionalProperties:
      type: object
      required: [input_size, lr, batch_size]
      properties:
        # a network outside the package: the module that registers it (allogrid.models.registry)
        module: {type: string, pattern: "^[A-Za-z_][A-Za-z0-9_]*([.][A-Za-z_][A-Za-z0-9_]*)*$"}
        input_size: {type: integer, minimum: 8}
        lr: {$ref: "#/$defs/posnum"}
        batch_size: {$ref: "#/$defs/posint"}
        epochs: {type: [integer, "null"], minimum: 1}  # null: train.epochs
        keep: {enum: [last, best_val]}
        alpha: {type: number, minimum: 0}
        beta: {type: number, minimum: 0}
  train:
    type: object
    additionalProperties: false
    required: [nets, frames, epochs, seed, device]
    properties:
      nets: {type: array, items: {type: string}, minItems: 1, uniqueItems: true}
      frames:
        type: array
        items: {enum: [allo, ego]}
        minItems: 1
        uniqueItems: true
      epochs: {$ref: "#/$defs/posint"}
      seed: {$ref: "#/$defs/nonnegint"}
      device: {enum: [auto, cpu, cuda, mps]}
      amp: {enum: [auto, bf16, "off"]}
      channels_last: {type: boolean}
      threads: {$ref: "#/$defs/nonnegint"}
      max_train_sequences: {$ref: "#/$defs/nonnegint"}
      val_fraction: {type: number, minimum: 0, maximum: 0.5}
      checkpoint_steps: {$ref: "#/$defs/nonnegint"}
      lr_schedule: {enum: [cosine, constant]}
      warmup_frac: {type: number, minimum: 0, maximum: 0.5}
  evaluate:
    type: object
    additionalProperties: false
    required: [baselines, bootstrap_samples, seed, batch_size, device, mse_over, static_threshold,
               baseline_input_size, extrapolation_spread_px, qualitative_sequences, lpips_url, lpips_sha256]
    properties:
      baselines: {type: array, items: {type: string}, uniqueItems: true}
      bootstrap_samples: {$ref: "#/$defs/posint"}
      seed: {$ref: "#/$defs/nonnegint"}
      batch_size: {$ref: "#/$defs/posint"}
      device: {enum: [auto, cpu, cuda, mps]}
      mse_over: {enum: [mask, frame]}
      static_threshold: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      baseline_input_size: {type: [integer, "null"], minimum: 32}
      extrapolation_spread_px: {type: number, minimum: 0}
      qualitative_sequences: {$ref: "#/$defs/nonnegint"}
      lpips_url: {type: string, minLength: 1}
      lpips_sha256: {type: string, pattern: "^[0-9a-f]{64}$"}
  report:
    type: object
    additionalProperties: false
    required: [profile, figure_horizons_s, plot_step_s, gif_fps, dpi]
    properties:
      profile: {type: string, minLength: 1}
      figure_horizons_s: {type: array, items: {$ref: "#/$defs/posnum"}, minItems: 1}
      plot_step_s: {$ref: "#/$defs/posnum"}
      gif_fps: {$ref: "#/$defs/posnum"}
      dpi: {type: integer, minimum: 30}
