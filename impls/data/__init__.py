"""Datasets.

* ``gp_datasets``: the small GP-experiment datasets (mountain car, maze);
* ``offline``: :class:`OfflineDataset`, the one dataset type the deep trainers consume;
* ``loaders.load_dataset(dataset_id)``: the one front door -- D4RL v2 hdf5 files (``d4rl``), Minari
  datasets (``minari_io``), datasets made by the forge (``forge``), the maze ids and .npz files
  (``builtin``), all as OfflineDataset; ``sources``: the dispatch on ids and a D4RL profile's
  source resolution (present / forge / blocked), ``loaders.load_or_forge`` its loading;
* ``forge``, ``cli`` (``cvp-datasets``): D4RL-style datasets made from Gymnasium MuJoCo v5;
* ``policies``, ``behaviour`` (``cvp-train-behaviour``): behaviour policies and the online SAC
  that trains them; shipped policies in ``behaviour_policies/``.
"""


from impls.data.loaders import load_dataset

__all__ = ["load_dataset"]
