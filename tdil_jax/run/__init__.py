"""The run machinery between the algorithm and the command lines: R runs of one program
(runs, batching, sweep_spec), the host loop (loop), the run directory (rundir), the end-of-run
report (results, metrics), the --seeds/--sweep program (sweep), the CPU note (cpu_note) and the
shared command-line plumbing (cli)."""
