"""The project's fuzzer: every reader fed mutated copies of files our own writers made.

One module per job:

- :mod:`.seeds`: the input kinds (from the format table, plus the motion field and the checkpoint)
  and their seeds;
- :mod:`.sample`: one input, its files in memory;
- :mod:`.mutate` (blind) and :mod:`.structured` (format-aware) mutations of one file, and
  :mod:`.havoc`, which stacks them over a whole input;
- :mod:`.targets`: what a worker calls with an input (``load`` and validate, ``load_field``,
  ``Trainer.load_checkpoint``);
- :mod:`.worker`: the worker process (many inputs each, memory capped) and the parent's handle on it;
- :mod:`.outcomes`: the outcome classes and the classifier;
- :mod:`.campaign`: a run to a budget, with counts and findings; :mod:`.findings` saves and replays them.

``bench/fuzz.py`` runs a long campaign; ``tests/test_fuzz.py`` a short fixed-seed one. See
``docs/reliability.md``.
"""
