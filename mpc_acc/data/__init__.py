"""Package data for mpc-acc: leader speed traces (drive_cycles/README.md), OpenACC extracts (openacc/README.md)."""
