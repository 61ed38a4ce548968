# Generated from params.yaml by allogrid.dvc_vars (the Snakefile and DVC's `scenes` stage keep it in step).
figure_scene: synth-test-0000  # the scene of the grids' Fig. 2 picture
# the set of train.nets, sorted: the report stage's parameter (DVC compares lists
# in order, and the order of train.nets changes no output)
nets:
  - lmc
  - prednet
  - predrnn
# the input sizes the sequences stage writes: its parameter (allogrid.workflow.DERIVED)
input_sizes: [64]
# one training per network and frame kind, with the file of the network's module
# (allogrid.workflow.network_source), a dependency of its trainings and evaluations only
trainings:
  lmc-allo:
    net: lmc
    frame: allo
    source: src/allogrid/models/lmc.py
  lmc-ego:
    net: lmc
    frame: ego
    source: src/allogrid/models/lmc.py
  prednet-allo:
    net: prednet
    frame: allo
    source: src/allogrid/models/prednet.py
  prednet-ego:
    net: prednet
    frame: ego
    source: src/allogrid/models/prednet.py
  predrnn-allo:
    net: predrnn
    frame: allo
    source: src/allogrid/models/predrnn.py
  predrnn-ego:
    net: predrnn
    frame: ego
    source: src/allogrid/models/predrnn.py
scenes:
  - synth-train-0000
  - synth-train-0001
  - synth-train-0002
  - synth-train-0003
  - synth-train-0004
  - synth-train-0005
  - synth-train-0006
  - synth-train-0007
  - synth-test-0000
  - synth-test-0001
  - synth-test-0002
  - synth-test-0003
  - synth-test-0004
  - synth-test-0005
  - synth-test-0006
  - synth-test-0007
