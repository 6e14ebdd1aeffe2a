"""The CasADi/IPOPT nonlinear MPC peer on paper-step20 (15 s receding horizon)."""

from _common import dump, header
from cadc.bench.suite import bench_nmpc

if __name__ == "__main__":
    header("NMPC peer (multiple shooting + IPOPT) [us per re-plan]")
    dump(bench_nmpc(quick=False))
