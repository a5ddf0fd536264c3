"""The sweep file: structure, distributions, seeds, and validation of every run before anything runs."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import ConfigError
from dualarm.study.seeds import draw_rng, run_seed
from dualarm.study.spec import load_sweep

HEAD = 'scenario = "paper"\ncontrollers = ["dmc"]\nseed = 4\n[set]\n"timing.samples" = 300\n"run.transient_s" = 0.1\n'


def _sweep(tmp_path, body: str, head: str = HEAD):
    f = tmp_path / "s.toml"
    f.write_text(head + body, encoding="utf-8")
    return load_sweep(f)


def test_grid_is_the_cartesian_product_in_file_order(tmp_path):
    s = _sweep(tmp_path, "[grid]\n\"sensor.latency_ms\" = [0, 5, 10]\n\"dmc.R\" = [1.0, 3.0]\n", head=HEAD.replace("seed = 4\n", "seed = 4\nruns = 2\n"))
    assert s.n_runs == 3 * 2 * 2
    assert s.cells[0] == {"sensor.latency_ms": 0, "dmc.R": 1.0} and s.cells[1] == {"sensor.latency_ms": 0, "dmc.R": 3.0}
    assert [s.cell_of(i) for i in range(4)] == [0, 0, 1, 1]
    sc = s.scenario(5)  # cell 2: latency 5, R 1
    assert (sc.sensor.latency_ms, sc.dmc.R, sc.timing.samples) == (5.0, 1.0, 300)


def test_seeds_come_from_the_master_seed_and_the_index_only(tmp_path):
    s = _sweep(tmp_path, '[random]\n"sensor.noise_std_mm" = { uniform = [0.01, 0.05] }\n"dmc.R" = { loguniform = [1.0, 10.0] }\n',
               head=HEAD.replace("seed = 4\n", "seed = 4\nruns = 50\n"))
    forward = [s.run_values(i) for i in range(50)]
    backward = [s.run_values(i) for i in reversed(range(50))][::-1]
    assert forward == backward  # no hidden state: any order, any process
    seeds = [o["seed"] for o, _ in forward]
    assert len(set(seeds)) == 50
    assert seeds[7] == int(np.random.SeedSequence(4, spawn_key=(7, 0)).generate_state(1, dtype=np.uint32)[0]) == run_seed(4, 7)
    rng = draw_rng(4, 7)
    assert forward[7][0]["sensor.noise_std_mm"] == rng.uniform(0.01, 0.05)
    assert forward[7][0]["dmc.R"] == float(np.exp(rng.uniform(np.log(1.0), np.log(10.0))))
    noise = np.array([o["sensor.noise_std_mm"] for o, _ in forward])
    assert noise.min() >= 0.01 and noise.max() <= 0.05


def test_normal_std_perturbs_the_nominal_vector(tmp_path):
    s = _sweep(tmp_path, '[random]\n"frames.master_base_to_slave_base.xyz_m" = { normal_std = 0.0002 }\n"calibration_error.rpy_deg" = { normal_std = 0.05 }\n',
               head=HEAD.replace("seed = 4\n", "seed = 4\nruns = 4000\n"))
    xyz = np.array([s.run_values(i)[0]["frames.master_base_to_slave_base.xyz_m"] for i in range(4000)])
    rpy = np.array([s.run_values(i)[1]["calibration_error.rpy_deg"] for i in range(4000)])
    nominal = np.array([1.2425, -0.3001, 0.0])
    # 4000 draws: the mean within 4 standard errors, the std within 5 %
    assert np.all(np.abs(xyz.mean(axis=0) - nominal) < 4 * 0.0002 / np.sqrt(4000))
    assert np.all(np.abs(xyz.std(axis=0) / 0.0002 - 1) < 0.05)
    assert np.all(np.abs(rpy.std(axis=0) / 0.05 - 1) < 0.05) and np.all(np.abs(rpy.mean(axis=0)) < 4 * 0.05 / np.sqrt(4000))


def test_fingerprint_follows_what_decides_the_numbers(tmp_path):
    a = _sweep(tmp_path, '[grid]\n"sensor.latency_ms" = [0, 5]\n')
    b = _sweep(tmp_path, '# a comment\n[grid]\n"sensor.latency_ms" = [0, 5]\n')
    c = _sweep(tmp_path, '[grid]\n"sensor.latency_ms" = [0, 6]\n')
    d = _sweep(tmp_path, '[grid]\n"sensor.latency_ms" = [0, 5]\n', head=HEAD.replace("seed = 4", "seed = 5"))
    assert a.fingerprint() == b.fingerprint()
    assert len({a.fingerprint(), c.fingerprint(), d.fingerprint()}) == 3


@pytest.mark.parametrize(
    "body, words",
    [
        ('[grid]\n"sensor.latency_m" = [0, 5]\n', "grid sensor.latency_m = 0: sensor.latency_m: unknown key"),
        ('[grid]\n"sensor.latency_ms" = [0, -5]\n', "grid sensor.latency_ms = -5: sensor.latency_ms: Input should be greater than or equal to 0"),
        ('[grid]\n"dmc.M" = [10, 60]\n', "grid dmc.M = 60: dmc: P=50 must be >= M=60"),
        ('[grid]\n"sensor.latency_ms" = []\n', "grid sensor.latency_ms: must be a non-empty list"),
        ('[random]\n"dmc.R" = { uniform = [3, 1] }\n', "random dmc.R: uniform needs [low, high] with low < high"),
        ('[random]\n"dmc.R" = { loguniform = [0, 1] }\n', "random dmc.R: loguniform needs low > 0"),
        ('[random]\n"dmc.R" = { gauss = 1 }\n', "random dmc.R: must be one table of uniform, loguniform, normal, normal_std, choice"),
        ('[random]\n"dmc.R" = { normal = { mean = -5.0, std = 0.1 } }\n', "random dmc.R = -"),
        ('[random]\n"calibration_error.xyz" = { normal_std = 1 }\n', "random calibration_error.xyz: unknown key"),
        ('[grid]\n"seed" = [1, 2]\n', "grid seed: every run's seed comes from the sweep's seed"),
        ('[grid]\n"path.y" = [-0.8, -20.0]\n', "grid path.y = -20.0: path: master cannot reach sample 0"),
        ('bogus = 1\n', "bogus: unknown key"),
    ],
)
def test_bad_sweeps_are_one_line_naming_axis_and_value(tmp_path, body, words):
    with pytest.raises(ConfigError) as e:
        _sweep(tmp_path, body).validate()
    msg = str(e.value)
    assert words in msg, msg
    assert "\n" not in msg and msg.startswith(str(tmp_path / "s.toml"))


def test_normal_std_of_an_automatic_placement_says_what_to_do(tmp_path):
    s = _sweep(tmp_path, '[random]\n"frames.master_base_to_slave_base.xyz_m" = { normal_std = 0.0002 }\n', head='scenario = "seam-line"\n')
    with pytest.raises(ConfigError, match="placed automatically: perturb calibration_error"):
        s.validate(reach=False)
