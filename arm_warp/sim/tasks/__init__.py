"""The tasks, one class a task registered by name (``base.register_task``); ``task_class(name)`` finds one.

Adding a task is a module of its own beside these, named in ``MODULES``; no other task changes.
"""

import importlib

from .base import HOME_Q, REGISTRY, REWARD_TERMS, Task, register_task

MODULES = ("grasp", "place", "assembly")
"""The task modules, in the order their tasks are listed; importing one registers its task."""
for _module in MODULES:
    importlib.import_module(f"{__name__}.{_module}")

TASK_NAMES = tuple(REGISTRY)
"""The registered tasks' names."""


def task_class(name: str) -> type[Task]:
    """The task registered as ``name``; one ``ValueError`` sentence if there is none."""
    if name not in REGISTRY:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(REGISTRY)}")
    return REGISTRY[name]


__all__ = ["HOME_Q", "REGISTRY", "REWARD_TERMS", "TASK_NAMES", "Task", "register_task", "task_class"]
