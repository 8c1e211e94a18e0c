#!/usr/bin/env bash
# Reproduce the paper's experiments: Tables I-III (scores PCO/PC/PO x adaptive/static diffusion
# x seeds 0,1,2 on the default scene) and the recovery after occlusion (adaptive vs static on
# the occlusion scene), then the report into outputs/paper/ (report.md, table*.csv, *.png).
#
#   scripts/reproduce_paper.sh                  # the whole thing (24 jobs, 2 at a time)
#   scripts/reproduce_paper.sh device=cuda      # any further arguments go to both sweeps
#
# The raw runs stay under outputs/sweeps/{paper_ablation,occlusion_recovery}/ (ignored by git);
# rerunning the script resumes: finished jobs are skipped, unfinished ones run again.
# Environment (all optional):
#   JOBS=2            jobs in parallel (joblib launcher), each with device.threads=1
#   THREADS=1         torch threads per job
#   FRAMES=N          track only the first N frames of each scene (capture.frames=N)
#   SEEDS=0,1,2       the seeds (default: the experiments' 0,1,2)
#   PARTICLES=N       diffusion.particles for every job (a multiple of 10 for static diffusion)
#   SWEEPS=DIR        where the runs go (default outputs/sweeps)
#   OUT=DIR           where the report goes (default outputs/paper)
#   PYTHON=python     the interpreter (default .venv/bin/python when there is one)
# A tiny end-to-end check, into a temporary folder:
#   FRAMES=20 SEEDS=0 PARTICLES=20 SWEEPS=/tmp/repro/sweeps OUT=/tmp/repro/paper scripts/reproduce_paper.sh
set -uo pipefail
cd "$(dirname "$0")/.."

if [ -n "${PYTHON:-}" ]; then PY=$PYTHON; elif [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python; fi
JOBS=${JOBS:-2}
THREADS=${THREADS:-1}
SWEEPS=${SWEEPS:-outputs/sweeps}
OUT=${OUT:-outputs/paper}

common=(hydra/launcher=joblib "hydra.launcher.n_jobs=$JOBS" "device.threads=$THREADS")
[ -n "${FRAMES:-}" ] && common+=("capture.frames=$FRAMES")
[ -n "${SEEDS:-}" ] && common+=("seed=$SEEDS")
[ -n "${PARTICLES:-}" ] && common+=("diffusion.particles=$PARTICLES")

status=0
for exp in paper_ablation occlusion_recovery; do
    cmd=("$PY" -m mocap_torch.track "experiment=$exp" "hydra.sweep.dir=$SWEEPS/$exp" "${common[@]}" "$@")
    echo "+ ${cmd[*]}"
    start=$(date +%s)
    if ! "${cmd[@]}"; then
        echo "reproduce_paper: the $exp sweep failed; the report shows what finished" >&2
        status=1
    fi
    echo "reproduce_paper: $exp took $(( $(date +%s) - start )) s"
done

report=("$PY" scripts/paper_tables.py "$SWEEPS/paper_ablation" "$SWEEPS/occlusion_recovery" --out "$OUT")
echo "+ ${report[*]}"
"${report[@]}" || status=1
exit $status
