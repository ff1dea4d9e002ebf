"""The contract is read, never hand-copied; configs that disagree with it are refused."""

import json

import pytest

from emoe.config import Config, ConfigError, ModelConfig
from emoe.contract import ContractError, canonical_hash, load_contract_file
from emoe.export import main as export_main
from emoe.model import INPUT_NAMES, OUTPUT_NAMES, EMoEPlanner


def test_contract_hash_matches_content(contract):
    assert len(contract.contract_hash) == 16
    assert canonical_hash(contract.raw) == contract.contract_hash


def test_edited_contract_is_refused(contract, tmp_path):
    raw = json.loads(json.dumps(contract.raw))
    raw["capacities"]["N_A"] = 32  # a hand edit without regenerating the hash
    p = tmp_path / "contract.json"
    p.write_text(json.dumps(raw))
    with pytest.raises(ContractError, match="does not match its content"):
        load_contract_file(p)


def test_model_interface_is_the_contracts(contract):
    assert tuple(s.name for s in contract.model_inputs) == INPUT_NAMES
    assert tuple(s.name for s in contract.model_outputs) == OUTPUT_NAMES
    cfg = ModelConfig().resolved(contract)
    assert (cfg.num_agents, cfg.num_static, cfg.num_polylines) == (contract.cap("N_A"), contract.cap("N_S"), contract.cap("N_M"))
    assert (cfg.history_steps, cfg.future_steps, cfg.num_anchors) == (contract.cap("T_H"), contract.cap("T_F"), contract.cap("K_A"))
    assert cfg.num_scenes == len(contract.scenes) == cfg.num_experts


def test_paper_defaults():
    cfg = ModelConfig()
    assert (cfg.d_model, cfg.encoder_layers, cfg.decoder_layers, cfg.num_experts, cfg.expert_hidden) == (128, 4, 4, 7, 512)
    assert cfg.state_dropout == 0.75
    assert Config().loss.k_r == 0.02


def test_n_a_mismatch_refused_at_build(contract):
    with pytest.raises(ConfigError, match=r"num_agents = 32 disagrees with the contract's N_A = 48"):
        EMoEPlanner(ModelConfig(num_agents=32), contract)


def test_expert_count_must_match_scenes(contract):
    with pytest.raises(ConfigError, match="num_experts"):
        ModelConfig(num_experts=4).resolved(contract)


def test_bad_config_files_refused(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"model": {"d_modle": 64}}))
    with pytest.raises(ConfigError, match="unknown keys"):
        Config.load(p)
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        Config.load(p)
    with pytest.raises(ConfigError, match="not found"):
        Config.load(tmp_path / "missing.json")
    p.write_text(json.dumps({"model": {"d_model": 30, "num_heads": 4}}))
    with pytest.raises(ConfigError, match="divisible"):
        Config.load(p).resolved()


def test_n_a_mismatch_refused_at_export(tmp_path, capsys):
    cfg = tmp_path / "bad.json"
    cfg.write_text(json.dumps({"model": {"num_agents": 32}}))
    out = tmp_path / "m.onnx"
    rc = export_main(["--out", str(out), "--config", str(cfg)])
    assert rc == 2
    assert "N_A = 48" in capsys.readouterr().err
    assert not out.exists()


def test_a_training_config_file_loads_as_its_network_and_losses():
    from pathlib import Path

    cfg = Config.load(Path(__file__).resolve().parents[1] / "configs" / "cpu-curve-anchor.json")
    assert cfg.model.d_model == 64 and cfg.model.trajectory_basis_degree == 9
    assert cfg.loss.mode_assignment == "anchor"


def _emoe_ipc():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "services" / "safety" / "python" / "emoe_ipc.py"
    spec = importlib.util.spec_from_file_location("emoe_ipc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_python_side_reads_status_reason_flag_and_stage_codes_from_the_contract():
    ipc = _emoe_ipc()
    c = ipc.Contract()
    bits = list(c.raw["reasons"].values())
    # one bit each, none shared
    assert all(b > 0 and b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)
    # the names the Rust side prints, including the two a hand copy had missed
    for name in ("non_finite", "deadline_missed", "collision_risk", "wrong_way", "inference_skipped"):
        assert c.reason_names(c.reason(name)) == [name]
    both = c.reason("off_road") | c.reason("no_candidates")
    assert set(c.reason_names(both)) == {"off_road", "no_candidates"}
    assert [c.status_name(c.status(n)) for n in ("candidate", "last_valid", "stop", "emergency_stop")] == [
        "candidate",
        "last_valid",
        "stop",
        "emergency_stop",
    ]
    assert c.status_name(250) == "unknown"
    assert c.flag("FALLBACK") == 1 << 3
    assert c.stage("perception-adapter") == 0 and c.stage("safety") == 3
    with pytest.raises(ipc.ContractError, match="no 'not_a_reason' in 'reasons'"):
        c.reason("not_a_reason")
