"""``python -m taskrl.tasks.metaworld.ship_task_lists``: build ML10 / ML45's task lists of seed 0
with the installed Meta-World and write them into the package
(:func:`taskrl.tasks.metaworld.benchmark.write_shipped_task_lists`). Run after a Meta-World
upgrade, then commit the new files (the old version's may go)."""

from taskrl.tasks.metaworld.benchmark import write_shipped_task_lists

if __name__ == "__main__":
    for written in write_shipped_task_lists():
        print(written)
