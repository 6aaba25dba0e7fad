"""``make bench``: every benchmark of the project, one after another (reported, not asserted)."""

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = [
    ["bench_env.py"],
    ["bench_dqn.py"],
    ["bench_eqlm_algebra.py", "--threads", "1"],
    ["bench_eqlm_algebra.py", "--threads", "0"],  # the libraries' default threads
    ["bench_eqlm.py"],
    ["bench_demos.py"],
]

if __name__ == "__main__":
    failed = []
    for name, *args in BENCHES:
        if not (HERE / name).exists():
            continue
        print(f"\n=== {name} {' '.join(args)} ===", flush=True)
        if subprocess.run([sys.executable, str(HERE / name), *args]).returncode:
            failed.append(name)
    sys.exit(1 if failed else 0)
