"""The tools around the agent: the Hardcore course evaluation (``falls``, ``terrain``) and
the generator of ``algos/README.md``'s tables (``flags``). They import the agent's core; the
core imports none of them."""
