"""The ten quality queries of docs/queries.md, run as written on SQLite and
PostgreSQL, against the same numbers computed with pandas from the base tables (never the views)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from querydoc import assert_same_rows, documented_queries

SINCE = "2026-11-30"                      # the day query 1 starts from
UNUSABLE_ATTRIBUTES = (129, 255, 256)


def test_the_document_has_the_ten_quality_queries():
    assert set(range(1, 11)) <= set(documented_queries())


# --- pandas from the base tables ------------------------------------------------------------

def _verdicts(flags: pd.DataFrame, source: str) -> pd.Series:
    mine = flags[flags["source"] == source].groupby("rack_serial")["status"]
    return mine.apply(lambda s: "fail" if (s == "fail").any() else "unknown" if (s == "unknown").any() else "pass")


@pytest.fixture(scope="module")
def base(quality_store) -> dict:
    flags = quality_store.table("quality_flags")
    judged = quality_store.table("gear_set_quality")
    reports = quality_store.table("cmm_reports")
    judged["tested_on"] = [None if pd.isna(d) else str(d) for d in judged["tested_on"]]
    judged = judged.merge(reports[["id", "batch"]].rename(columns={"id": "cmm_report_id"}), how="left")
    judged["batch"] = judged["batch"].where(judged["batch"].notna(), None)
    judged["measured_verdict"] = judged["rack_serial"].map(_verdicts(flags, "measured"))
    judged["predicted_verdict"] = judged["rack_serial"].map(_verdicts(flags, "predicted"))
    fails = flags[(flags["source"] == "predicted") & (flags["status"] == "fail")].groupby("rack_serial").size()
    judged["n_predicted_fail"] = judged["rack_serial"].map(fails).fillna(0)
    classes = quality_store.table("rack_quality").set_index("cmm_report_id")["overall_class"]
    judged["overall_class"] = judged["cmm_report_id"].map(classes)
    versions = quality_store.table("model_versions").rename(columns={"id": "model_version_id", "name": "version"})
    flags = flags.merge(versions[["model_version_id", "version"]], how="left")
    return {"flags": flags, "judged": judged, "reports": reports, "values": quality_store.table("cmm_values"),
            "predictions": quality_store.table("predictions").merge(versions[["model_version_id", "version"]]),
            "runs": quality_store.table("bench_runs")}


def _yield(tested: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    grouped = tested.groupby(by, dropna=False)["measured_verdict"]
    out = pd.DataFrame({"tested": grouped.size(), "passed": grouped.apply(lambda v: (v == "pass").sum()),
                        "failed": grouped.apply(lambda v: (v == "fail").sum()),
                        "unknown": grouped.apply(lambda v: (v == "unknown").sum())}).reset_index()
    out["yield_fraction"] = out["passed"] / out["tested"]
    return out


def expected_1(b):
    judged = b["judged"]
    tested = judged[judged["tested_on"].notna() & (judged["tested_on"] >= SINCE)]
    return _yield(tested, ["station"])[["station", "tested", "passed", "failed", "unknown", "yield_fraction"]]


def expected_2(b):
    tested = b["judged"][b["judged"]["tested_on"].notna()]
    return _yield(tested, ["tested_on", "product_id"])[["tested_on", "product_id", "tested", "passed",
                                                        "yield_fraction"]]


def expected_3(b):
    tested = b["judged"][b["judged"]["tested_on"].notna()].assign(
        batch=lambda f: f["batch"].fillna("(none)"))
    return _yield(tested, ["batch"])[["batch", "tested", "failed", "yield_fraction"]]


def expected_4(b):
    judged, values = b["judged"], b["values"]
    values = values[values["report_id"].isin(judged["cmm_report_id"].dropna())
                    & values[["value", "nominal", "lower_limit", "upper_limit"]].notna().all(axis=1)
                    & ~values["attribute"].isin(UNUSABLE_ATTRIBUTES)]
    values = values.merge(judged[["cmm_report_id", "product_id", "batch"]].rename(columns={"cmm_report_id": "report_id"}))
    values = values.assign(dev=values["value"] - values["nominal"], lo=values["lower_limit"] - values["nominal"],
                           hi=values["upper_limit"] - values["nominal"], batch=values["batch"].fillna("(none)"))
    g = values.groupby(["product_id", "batch", "kind"])
    out = pd.DataFrame({"unit": g["unit"].min(), "n": g.size(), "mean_dev": g["dev"].mean(),
                        "std_dev": g["dev"].std(ddof=1), "lo": g["lo"].min(), "hi": g["hi"].max()}).reset_index()
    out["cp"] = (out["hi"] - out["lo"]) / (6 * out["std_dev"])
    out["cpk"] = np.minimum(out["hi"] - out["mean_dev"], out["mean_dev"] - out["lo"]) / (3 * out["std_dev"])
    out = out[out["std_dev"] > 0].sort_values(["cpk", "kind"]).head(5)
    return out[["product_id", "batch", "kind", "unit", "n", "mean_dev", "std_dev", "cp", "cpk"]]


def expected_5(b):
    j = b["judged"]
    rows = j[(j["predicted_verdict"] == "fail") & (j["measured_verdict"] == "pass")]
    return rows[["gear_set_serial", "overall_class", "n_predicted_fail", "measured_verdict"]]


def expected_6(b):
    j = b["judged"]
    rows = j[j["tested_on"].isna() & (j["predicted_verdict"] != "pass")]
    return rows[["rack_serial", "product_id", "overall_class", "predicted_verdict", "n_predicted_fail"]]


def expected_7(b):
    tested = b["judged"].loc[b["judged"]["tested_on"].notna(), "rack_serial"]
    flags = b["flags"][(b["flags"]["source"] == "measured") & b["flags"]["rack_serial"].isin(tested)]
    return flags.groupby(["check_name", "status"]).size().rename("gear_sets").reset_index()


def _pairs(b) -> pd.DataFrame:
    flags = b["flags"]
    tested = b["judged"].loc[b["judged"]["tested_on"].notna(), "rack_serial"]
    predicted = flags[(flags["source"] == "predicted") & flags["rack_serial"].isin(tested)]
    measured = flags[flags["source"] == "measured"][["rack_serial", "check_name", "status"]]
    return predicted.merge(measured, on=["rack_serial", "check_name"], suffixes=("_predicted", "_measured"))


def expected_8(b):
    pairs = _pairs(b)
    pairs["agreed"] = pairs["status_predicted"] == pairs["status_measured"]
    g = pairs.groupby(["check_name", "version"])
    out = pd.DataFrame({"gear_sets": g.size(), "agreed": g["agreed"].sum()}).reset_index()
    out["agreement"] = out["agreed"] / out["gear_sets"]
    return out.rename(columns={"version": "model_version"})


def expected_9(b):
    pairs = _pairs(b)
    pairs = pairs[(pairs["check_name"] == "yoke_clearance") & (pairs["version"] == "analytical")]
    return pairs.groupby(["status_predicted", "status_measured"]).size().rename("n").reset_index()


def expected_10(b):
    p = b["predictions"].merge(b["runs"][["id", "test"]].rename(columns={"id": "bench_run_id"}))
    g = p.groupby(["version", "test"])
    return pd.DataFrame({
        "n_ok": g["status"].apply(lambda s: (s == "ok").sum()), "n_error": g["status"].apply(lambda s: (s == "error").sum()),
        "yoke_rms_mean_um": g["yoke_rms_um"].mean(), "yoke_rms_max_um": g["yoke_rms_um"].max(),
        "roll_rms_mean_deg": g["roll_rms_deg"].mean(), "force_rms_mean_n": g["force_rms_N"].mean(),
        "torque_rms_mean_nm": g["torque_rms_Nm"].mean()}).reset_index()


EXPECTED = {1: expected_1, 2: expected_2, 3: expected_3, 4: expected_4, 5: expected_5, 6: expected_6,
            7: expected_7, 8: expected_8, 9: expected_9, 10: expected_10}


@pytest.mark.parametrize("number", sorted(EXPECTED))
def test_documented_query_matches_pandas(quality_store, base, number):
    assert_same_rows(quality_store.frame(documented_queries()[number]), EXPECTED[number](base))
