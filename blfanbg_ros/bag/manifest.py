"""The run manifest (``blfanbg_manifest`` metadata record): built, hashed, parameters read back."""

from __future__ import annotations

import hashlib
import json
from typing import Dict, Optional, Tuple

import numpy as np

from blfanbg_ros import __version__

MANIFEST_NAME = "blfanbg_manifest"
# metadata record holding the bag's custom_data as it stood when written (at open and at each change), so that
# a file whose metadata.yaml is lost (a killed recorder) gets it back from ``bag recover``: the gap check and the
# report read the run's shape from it (blfanbg.log_time, blfanbg.timing.mode, blfanbg.decimation)
CUSTOM_DATA_NAME = "blfanbg_custom_data"


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def params_hash(sim_params: Dict, controller_params: Dict) -> str:
    """sha256 of the canonical JSON of both nodes' resolved parameters."""
    doc = {"blfanbg_sim": sim_params, "blfanbg_controller": controller_params}
    return hashlib.sha256(canonical_json(doc).encode("utf-8")).hexdigest()


def _jsonable(v):
    import array
    if isinstance(v, array.array):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def build_manifest(sim_params: Optional[Dict], controller_params: Optional[Dict], controller: str = "",
                   scenario: str = "", source: str = "",
                   options: Optional[Dict[str, Dict]] = None) -> Dict[str, str]:
    """The ``blfanbg_manifest`` metadata record (string values, as MCAP metadata requires).

    ``sim_params`` / ``controller_params`` are the scenario (schema scope
    ``scenario``), which ``params_sha256`` covers; ``options`` maps a node name to
    its node-scope values (timing mode, timeouts), recorded as
    ``options.<node>`` beside them but not hashed, so a ROS run and a
    ``blfanbg simulate`` run of one scenario share a hash.
    """
    sim = _jsonable(dict(sim_params or {}))
    ctrl = _jsonable(dict(controller_params or {}))
    if not controller:
        controller = str(ctrl.get("controller.type", ""))
    extra = {f"options.{node}": canonical_json(_jsonable(dict(values))) for node, values in (options or {}).items()}
    return {**extra, 
        "package": "blfanbg_ros",
        "version": __version__,
        "source": source,
        "scenario": scenario,
        "controller": controller,
        "params.blfanbg_sim": canonical_json(sim),
        "params.blfanbg_controller": canonical_json(ctrl),
        "params_sha256": params_hash(sim, ctrl),
    }


def manifest_custom_data(manifest: Dict[str, str]) -> Dict[str, str]:
    """The run's identity in metadata.yaml's ``custom_data``: controller, scenario, parameter hash (and the
    package version).  Offline bags and the recorder's ROS bags both carry exactly these keys."""
    return {"blfanbg.version": manifest.get("version", __version__),
            "blfanbg.controller": manifest.get("controller", ""), "blfanbg.scenario": manifest.get("scenario", ""),
            "blfanbg.params_sha256": manifest.get("params_sha256", "")}


def custom_data_of(rec) -> Optional[Dict[str, str]]:
    """The custom_data an MCAP Metadata record carries, or None: all of it in a ``CUSTOM_DATA_NAME`` record or in
    the ``rosbag2`` record (its serialized metadata), the run's identity in the manifest."""
    if rec.name == CUSTOM_DATA_NAME:
        return dict(rec.metadata)
    if rec.name == MANIFEST_NAME:
        return manifest_custom_data(rec.metadata)
    if rec.name == "rosbag2":
        import yaml
        try:
            meta = yaml.safe_load(rec.metadata.get("serialized_metadata", "")) or {}
            meta = meta.get("rosbag2_bagfile_information", meta)  # rosbag2 may wrap it, as metadata.yaml does
            return {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
        except (yaml.YAMLError, AttributeError):
            return None
    return None


def _params_from_manifest(manifest: Dict[str, str]) -> Tuple[Dict, Dict]:
    def load(key):
        try:
            return json.loads(manifest.get(key, "{}") or "{}")
        except ValueError:
            return {}
    return load("params.blfanbg_sim"), load("params.blfanbg_controller")
