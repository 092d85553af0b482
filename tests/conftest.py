"""The order in which `make test` hands the test modules to its workers.

`make test` spreads the modules over the cores (pytest-xdist, ``--dist loadfile
--no-loadscope-reorder``: a module's tests and fixtures stay on one worker, and the modules
are handed out in the order set here). Modules with slow tests go first, and a module that
sets ``START_FIRST = True`` (the learning test, the longest) before all, so that no
multi-minute module starts last while the other worker has nothing left to do. Each module
stays in one piece, so its module-scoped fixtures are made once.

Ray starts its trial workers at nice 15, below every other process of the suite: beside the
learning test's pool they got a few percent of a core, and a Tune test could run past its
timeout. The suite runs them at the priority of its other processes.
"""

import os

os.environ.setdefault("RAY_worker_niceness", "0")  # read by each Ray instance a test starts


def _module(item) -> str:
    return item.nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(items):
    slow = {_module(item) for item in items if item.get_closest_marker("slow")}
    first = {_module(item) for item in items if getattr(getattr(item, "module", None), "START_FIRST", False)}
    items.sort(key=lambda item: (_module(item) not in first, _module(item) not in slow))  # stable
