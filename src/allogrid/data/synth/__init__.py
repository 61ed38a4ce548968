"""Synthetic urban driving data in nuScenes' format: ``generate_dataroot(params)``.

The modules, in the order a scene is made: ``world`` (roads and static structure),
``paths`` (lane routes, sidewalk walks), ``traffic`` (who drives and walks where),
``agents`` (the interaction model), ``lidar`` (ray casting), ``scene`` (one scene's
simulation), ``writer`` (nuScenes records and sweep files), ``truth`` (the static structure a grid
is scored against), ``dataroot`` (all scenes). ``gaps`` puts a gap into a written scene's sweep
chain (tests); ``full_size`` writes tables at nuScenes' size.
"""
