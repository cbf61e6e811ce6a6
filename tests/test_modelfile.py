"""Model files (workbench.model/1): round trips and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import ModelError
from workbench.modelfile import SCHEMA, load_model, load_model_file, save_model
from workbench.models import paper_model


def test_round_trip_continuous_with_delay_extras_and_metadata(tmp_path):
    pm = paper_model()
    m = pm.to_statespace()
    m = type(m)(m.A, m.B, m.C, m.D, 0.0, np.linspace(0, 5e-5, 6), m.input_names, m.output_names)
    extras = {"modal_omega": pm.omega, "modal_zeta_std": 0.1 * pm.zeta, "kind": np.arange(8)}
    path = save_model(tmp_path / "m.npz", m, extras=extras, metadata={"source": "paper", "n": np.int64(3)})
    back, ex, meta = load_model_file(path)
    for k in ("A", "B", "C", "D", "input_delay"):
        np.testing.assert_array_equal(getattr(back, k), getattr(m, k))
    assert back.dt == 0 and back.input_names == m.input_names and back.output_names == m.output_names
    assert set(ex) == set(extras) and ex["kind"].dtype.kind == "i"
    np.testing.assert_array_equal(ex["modal_omega"], pm.omega)
    assert meta == {"source": "paper", "n": 3}
    # same frequency response after the round trip
    f = np.array([10.0, 918.4])
    np.testing.assert_allclose(load_model(path).frequency_response(f), m.frequency_response(f), rtol=1e-14)


def test_round_trip_discrete(tmp_path):
    d = paper_model().to_statespace().c2d(1e-4)
    back = load_model(save_model(tmp_path / "d.npz", d))
    assert back.dt == pytest.approx(1e-4)
    np.testing.assert_array_equal(back.A, d.A)


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_errors_name_the_field(tmp_path):
    A, B, C, D = np.zeros((2, 2)), np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 1))
    ok = dict(schema=np.array(SCHEMA), A=A, B=B, C=C, D=D, dt=np.array(0.0))
    with pytest.raises(ModelError, match="schema: expected"):
        load_model(_write(tmp_path / "a.npz", **{**ok, "schema": np.array("workbench.model/0")}))
    no_schema = {k: v for k, v in ok.items() if k != "schema"}
    with pytest.raises(ModelError, match="schema: missing"):
        load_model(_write(tmp_path / "b.npz", **no_schema))
    no_c = {k: v for k, v in ok.items() if k != "C"}
    with pytest.raises(ModelError, match="C: missing"):
        load_model(_write(tmp_path / "c.npz", **no_c))
    with pytest.raises(ModelError, match=r"B: expected shape \(2, n\)"):
        load_model(_write(tmp_path / "d.npz", **{**ok, "B": np.zeros((3, 1))}))
    with pytest.raises(ModelError, match="dt: expected"):
        load_model(_write(tmp_path / "e.npz", **{**ok, "dt": np.zeros(2)}))
    with pytest.raises(ModelError, match="input_delay"):
        load_model(_write(tmp_path / "f.npz", **ok, input_delay=np.zeros(3)))
    with pytest.raises(ModelError, match="metadata: expected a JSON"):
        load_model(_write(tmp_path / "g.npz", **ok, metadata=np.array("{not json")))
    with pytest.raises(ModelError, match="bogus: unknown field"):
        load_model(_write(tmp_path / "h.npz", **ok, bogus=np.zeros(1)))
    with pytest.raises(ModelError, match="no model file"):
        load_model(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a readable"):
        load_model(tmp_path / "junk.npz")
    assert load_model(_write(tmp_path / "ok.npz", **ok)).n_states == 2


def test_save_rejects_bad_arguments(tmp_path):
    m = paper_model().to_statespace()
    with pytest.raises(ModelError, match="model: expected a StateSpaceModel"):
        save_model(tmp_path / "x.npz", paper_model())
    with pytest.raises(ModelError, match="extras"):
        save_model(tmp_path / "x.npz", m, extras={"obj": np.array([object()])})
    with pytest.raises(ModelError, match="metadata"):
        save_model(tmp_path / "x.npz", m, metadata={"bad": object()})
    assert not (tmp_path / "x.npz").exists()


def test_one_npz_container_for_models_controllers_and_datasets(tmp_path):
    """The three NPZ formats share workbench.io's container: schema tag, JSON metadata, one error shape."""
    from workbench.controllers.files import SCHEMA as CONTROLLER_SCHEMA
    from workbench.controllers.files import load_controller
    from workbench.data import SCHEMA as DATASET_SCHEMA
    from workbench.data import load_dataset
    from workbench.errors import ControllerError, DatasetError
    from workbench.io import load_npz, save_npz

    path = save_model(tmp_path / "m.npz", paper_model().to_statespace(), metadata={"a": 1})
    content = load_npz(path, schema=SCHEMA, error=ModelError)
    assert content.metadata == {"a": 1} and {"A", "B", "C", "D", "dt"} <= set(content.arrays)
    assert "schema" not in content.arrays and "metadata" not in content.arrays
    for load, error, expected in ((load_controller, ControllerError, CONTROLLER_SCHEMA),
                                  (load_dataset, DatasetError, DATASET_SCHEMA)):
        with pytest.raises(error) as info:
            load(path)
        msg = str(info.value)
        assert msg.startswith("schema:") and expected in msg and SCHEMA in msg and "m.npz" in msg, msg
    with pytest.raises(ModelError, match="arrays: .*'schema'"):
        save_npz(tmp_path / "x.npz", {"schema": np.zeros(1)}, schema=SCHEMA, error=ModelError)
    with pytest.raises(ModelError, match="metadata: expected a mapping"):
        save_npz(tmp_path / "x.npz", {}, schema=SCHEMA, metadata=[1, 2], error=ModelError)
    assert not (tmp_path / "x.npz").exists()
