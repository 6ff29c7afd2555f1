"""The shipped scenes and data, installed with the package as ``crowdfv.examples``.

The scene files (``*.toml``) and the measured data (``validation/*.tsv``) of this folder are package
data, so that ``crowdfv bench``, ``verify`` and ``validate`` find them from any folder after a plain
``pip install``; :func:`crowdfv._paths.examples_dir` is where they are. The scripts here are
examples to run (``python examples/own_the_loop.py``), not modules to import.
"""
