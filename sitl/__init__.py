"""Software in the loop: the simulator process, the launcher of both processes, the report."""
