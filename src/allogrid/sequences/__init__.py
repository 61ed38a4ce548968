"""From per-scene grid windows to the train and test sets the networks read.

The grids stage renders, for every scene, windows of ``frames_in + frames_out`` frames in
both views. This package gathers them into one array per split and frame kind, at every
input size a network asks for, and prepares the test set as the paper does (Section V-A):
outside the common region of each frame both grids are blacked out, inputs and targets
alike, so allo- and ego-centric predictions are scored on the same part of the scene.

Outputs (one folder per frame kind, see docs/file-formats.md), only what a later stage reads:

- ``train_<size>.npy``  uint8 (N, T, 3, size, size), all windows of the training scenes
- ``test_<size>.npy``   uint8 (N, T, 3, size, size), the disjoint test windows, masked
- ``test_mask_<size>.npy`` bool (N, T, size, size), the common region at that size
- ``train_last_input_velocity_<size>.npy``, ``test_last_input_velocity_<size>.npy``
  float16 (N, 2, size, size): the filter's per-cell velocity (v_col, v_row) [m/s] at each
  window's last input frame (the only frame the extrapolation baseline and the hybrid heads
  read), in the view's image axes, resized with the images (magnitudes stay m/s: a pixel's
  displacement per frame is ``v * dt_s / (size_m / size)``) and, in the test set, zero
  outside the common region
- ``test_future_velocity_<size>.npy`` float16 (N, frames_out, 2, size, size), at the largest
  size alone: the velocity of every frame after the inputs of the test windows, converted
  and masked as the last input frame's; the reference of the velocity end-point error
- ``test_ego_pose.npy`` float64 (N, T, 3), ego x, y [m] and yaw [rad] in the global frame
- ``meta.json``         which scene and window every row came from, sizes, counts (against
  the paper's, and the scenes left without a window), the views' side ``size_m`` and
  ``dt_s`` (to turn the velocities into pixels per frame)

Before writing, the output's file system is checked for room for the whole folder
(``build.split_bytes``).

The modules: ``windows`` (which windows of which grid files, checked to fit together, and
the counts), ``resize`` (frames, masks and velocities at a network's input size),
``build`` (the folder written, after a check that the disk has room) and ``files`` (what
training, evaluation and the report read of a folder).
"""
