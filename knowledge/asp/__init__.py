"""The ``asp`` backend: clingo over a task's generated ``task.lp``."""
