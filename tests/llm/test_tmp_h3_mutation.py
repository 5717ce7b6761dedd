import pytest
import test_secrets as ts

@pytest.mark.parametrize("which", ["settings", "config", "store", "app"])
def test_mutant(tmp_path, monkeypatch, caplog, capfd, which):
    import causalplan.planners.llm as pl, causalplan.experiments.config as cfg, causalplan.experiments.store as st, causalplan.cli.app as app
    if which == "settings": monkeypatch.setattr(pl, "redact_url", lambda u: u)
    if which == "config": monkeypatch.setattr(cfg, "redact_json", lambda v: v)
    if which == "store":
        monkeypatch.setattr(pl, "redact_url", lambda u: u); monkeypatch.setattr(st, "redact_json", lambda v: v)
    if which == "app":
        import causalplan.llm.backends.openai_compat as oc
        monkeypatch.setattr(oc, "_short", lambda t, n=120: str(t))
    with pytest.raises(AssertionError) as info:
        ts.test_no_secret_in_store_cache_logs_stderr_or_report(tmp_path, monkeypatch, caplog, capfd)
    print(which, str(info.value)[:600])
