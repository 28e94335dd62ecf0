#!/usr/bin/env bash
# The benchmark's dense bed in LAMMPS, for comparing the CPU oracle with it on one machine:
# N spheres of diameter 1 m packed face-centred cubic (12 contacts each, overlap 0.5 %),
# gravity tilted 20°, every core (OpenMP if the build has it, else MPI ranks), once with
# pair_style gran/hooke (against the paper's law) and once with gran/hooke/history (against the
# granular law: k_t = 2/7 k, γ_t = γ_n / 2, μ 0.5, as the dry preset). Prints particle-steps/s.
# Coefficients match the crate's dry preset: k = 2e5 N/m and damping 1700 N·s/m, which LAMMPS
# takes per effective mass (gamma_n = 1700 / 77.4 kg ≈ 22 /s).
#
#   crates/avalanche-run/lammps_dense_bed.sh [N=100000] [STEPS=200]
#
# Needs LAMMPS (`apt-get install lammps`, or PyPI's `lammps` with `mpich`); compare with
# `cargo run --example bench -- --sizes N`.
set -euo pipefail
n=${1:-100000}
steps=${2:-200}
lmp=$(command -v lmp || command -v lmp_serial || true)
[ -n "$lmp" ] || { echo "LAMMPS not found: apt-get install lammps" >&2; exit 1; }
threads=$(nproc)
# Four layers of FCC cells, about N atoms.
side=$(python3 -c "import math; print(max(1, math.ceil(math.sqrt($n / 16))))")
for style in gran/hooke gran/hooke/history; do
dir=$(mktemp -d)
cat > "$dir/in.bed" <<LMP
units           si
atom_style      sphere
boundary        p p f
comm_modify     vel yes
lattice         fcc 1.4071 origin 0.1 0.1 0.36
region          box block 0 $side 0 $side 0 12 units lattice
create_box      1 box
region          bed block 0 $side 0 $side 0 4 units lattice
create_atoms    1 region bed
set             type 1 diameter 0.995
set             type 1 density 300
neighbor        0.2 bin
neigh_modify    delay 0 every 1 check yes
pair_style      $style 2e5 NULL 22 NULL 0.5 0
pair_coeff      * *
fix             integrate all nve/sphere
fix             floor all wall/gran hooke 2e5 NULL 22 NULL 0.5 0 zplane 0.0 NULL
fix             gravity all gravity 9.81 vector 0.342 0 -0.940
timestep        0.0035
thermo          0
run             $steps
LMP
cd "$dir"
if OMP_NUM_THREADS=$threads "$lmp" -sf omp -pk omp "$threads" -in in.bed -log log.txt >/dev/null 2>&1; then
  how="$threads OpenMP threads"
else
  mpirun --allow-run-as-root -np "$threads" "$lmp" -in in.bed -log log.txt >/dev/null
  how="$threads MPI ranks"
fi
out=$(cat log.txt)
cd - >/dev/null
line=$(echo "$out" | grep -m1 "^Loop time")
atoms=$(echo "$line" | sed -E 's/.* with ([0-9]+) atoms.*/\1/')
secs=$(echo "$line" | sed -E 's/^Loop time of ([0-9.e+-]+) .*/\1/')
python3 -c "print(f'LAMMPS $style, {$atoms} atoms, $how: {$atoms * $steps / $secs / 1e6:.3f} M particle-steps/s ({$secs / $steps * 1e3:.2f} ms/step)')"
rm -rf "$dir"
done
# The same bed through bevy_avalanche (GPU pipeline and CPU oracle), both laws, in the same
# command (unless LAMMPS_ONLY is set, as benches/gpu.sh does).
if [ -z "${LAMMPS_ONLY:-}" ] && command -v cargo >/dev/null; then
  cargo run --quiet --example bench -- --sizes "$atoms" --seconds 2 --paper 2>/dev/null
  cargo run --quiet --example bench -- --sizes "$atoms" --seconds 2 2>/dev/null
fi
