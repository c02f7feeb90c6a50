"""VINet (Clark et al., AAAI 2017) and its ablations: model, data, losses, training, plugins.

Modules: :mod:`.geometry` (batched torch SO(3)/SE(3)), :mod:`.config` (presets ``paper``,
``small``, ``tiny``), :mod:`.model` (the network), :mod:`.data` and :mod:`.batcher` (frame
pairs with every IMU sample, stateful-BPTT windows), :mod:`.losses` (se(3)/SE(3) losses and the
joint update), :mod:`.train` (the entry point), :mod:`.train_options`, :mod:`.weight_init`,
:mod:`.train_loop` and :mod:`.train_data` (training), :mod:`.option_values` (the ``KEY=VALUE``
options of training), :mod:`.stage` and :mod:`.recipe` (one training run, and recipes of
several; the shipped ones in ``recipes/``), :mod:`.flow_pretrain` (encoder pretraining on exact
flow), :mod:`.flownet_import` (FlowNetS weights), :mod:`.checkpoint` (state dict + JSON model
card), :mod:`.weight_average`, :mod:`.inference`, :mod:`.estimator` (plugins ``vinet``,
``vinet-aug``, ``vnet``).

Importing this package is cheap; torch loads with the modules that need it.
"""
