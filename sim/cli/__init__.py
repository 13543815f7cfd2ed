"""Every command of the simulator: the only modules that parse arguments.

Run them as ``python -m sim COMMAND [options]`` (or ``uavsim COMMAND`` once installed);
``python -m sim.run`` is kept as the short name of ``python -m sim run``. Each command is a module
here with ``main(argv) -> exit status``; the libraries below this package never parse arguments.
"""
from __future__ import annotations

COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("sim.cli.run", "fly one mission and write its results"),
    "experiments": ("sim.cli.experiments", "fly an experiment protocol (sweeps, on Ray), tabulate it, draw its figures"),
    "oracle": ("sim.cli.oracle", "the best adaptive curve any rule could reach on a labelled field"),
    "regimes": ("sim.cli.regimes", "the regime map: where adaptation pays, the oracle beside the rules"),
    "rl-train": ("sim.cli.rl_train", "train the PPO baseline on the replay fidelity (extra [rl])"),
    "rl-eval": ("sim.cli.rl_eval", "fly the learned policy on a protocol's test fields beside the rules"),
    "bench": ("sim.cli.bench", "speed and memory of every stage; the last line is one JSON object"),
    "farm-bench": ("sim.cli.farm_bench", "painting a farm field cold, and reading it back from its tiles"),
    "parity": ("sim.cli.parity", "TinyRenderer against EGL: image difference and segmentation mIoU per level"),
    "gsd-diagnosis": ("sim.cli.gsd_diagnosis", "per-GSD scores and label flips of the same ground seen at several GSDs"),
    "field-stats": ("sim.cli.field_stats", "how uneven a field is at footprint scale"),
    "field-preview": ("sim.cli.field_preview", "the procedural field beside real fields at one scale"),
    "datasets": ("sim.cli.datasets", "download public datasets (WeedMap) as field folders"),
    "dataset-reference": ("sim.cli.dataset_reference", "make or check the manifests of the project's WeedMap copies"),
    "wind-envelope": ("sim.cli.wind_envelope", "up to which wind a mission completes with its capture tolerances"),
    "int8-trial": ("sim.cli.int8_trial", "int8 ERFNet against fp32: speed, label agreement, per-GSD mIoU, the ship verdict"),
    "offline-init": ("sim.cli.offline_init", "rewrite the default init field's shipped initialisation"),
    "train-data": ("sim.cli.train_data", "render ERFNet training / validation pairs with the simulator's camera"),
    "train": ("sim.cli.train_net", "train ERFNet on rendered pairs (fresh, further from earlier weights, or resumed)"),
    "calibrate": ("sim.cli.calibrate", "per-class logit offsets fitted on a calibration field, folded into the weights"),
    "evaluate": ("sim.cli.evaluate_net", "mIoU per GSD bin of a set of weights on held-out fields"),
    "context-pass": ("sim.cli.context_pass", "choose the network's context pass on validation renders, record it with the weights"),
}
