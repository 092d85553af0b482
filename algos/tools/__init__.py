"""The tools around the agent: the Hardcore course evaluation (``falls``, ``terrain``),
GIFs (``gif``), the TensorBoard mirror (``tensorboard``) and the generator of
``algos/README.md``'s tables (``flags``). They import the agent's core; the core imports
none of them, but for the command lines' ``--tensorboard`` and ``--gif``."""
