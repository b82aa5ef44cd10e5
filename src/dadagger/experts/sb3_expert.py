"""A saved Stable-Baselines3 model (.zip) as an expert that labels with its deterministic action.

By default nothing in the zip is unpickled: SB3's own ``load`` unpickles the spaces and
schedules in the zip's ``data``, so a crafted zip would run code. Instead the standard MLP
policies (SAC, TD3/DDPG, PPO/A2C, DQN) are rebuilt from the readable fields of ``data`` (each
space's ``_shape``, ``dtype``, ``low``, ``high``, ``n``; ``policy_kwargs``) and the weights in
``policy.pth`` (``torch.load(..., weights_only=True)``). Any other zip is refused with a message;
``trust_pickle=True`` (``--trust-pickle``) hands it to SB3's loader instead. Loads on CPU.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.errors import UserError

ALGOS = ("SAC", "TD3", "PPO", "A2C", "DQN", "DDPG")
TRUST = "--trust-pickle loads it with SB3 itself, which runs any code the zip holds"

# policy class name (from its readable __init__) -> algorithms it serves, its default activation
_POLICIES = {
    ("stable_baselines3.sac.policies", "SACPolicy"): (("SAC",), "ReLU"),
    ("stable_baselines3.td3.policies", "TD3Policy"): (("TD3", "DDPG"), "ReLU"),
    ("stable_baselines3.common.policies", "ActorCriticPolicy"): (("PPO", "A2C"), "Tanh"),
    ("stable_baselines3.dqn.policies", "DQNPolicy"): (("DQN",), "ReLU"),
}
_ACTIVATIONS = (
    "ReLU",
    "Tanh",
    "ELU",
    "LeakyReLU",
    "GELU",
    "SiLU",
    "Sigmoid",
    "Softplus",
    "Mish",
    "SELU",
    "CELU",
    "ReLU6",
    "Hardtanh",
    "Hardswish",
    "Tanhshrink",
    "Identity",
)
# policy_kwargs that do not change the deterministic action of an MLP policy
_INERT_KWARGS = {
    "net_arch",
    "activation_fn",
    "log_std_init",
    "ortho_init",
    "optimizer_class",
    "optimizer_kwargs",
    "n_critics",
    "share_features_extractor",
    "normalize_images",
    "use_expln",
    "clip_mean",
    "full_std",
    "features_extractor_kwargs",
}

# Saved schedules are cloudpickled functions that often fail to load under another Python;
# predict() never uses them, so (like rl-baselines3-zoo) we replace them with constants.
_CUSTOM_OBJECTS = {
    "learning_rate": 0.0,
    "lr_schedule": lambda _: 0.0,
    "clip_range": lambda _: 0.0,
}


# --- the zip ----------------------------------------------------------------------------------


def _read_data(path: Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 zip, parsed as plain JSON (nothing in it is unpickled)."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise UserError(f"{path}: not a Stable-Baselines3 model zip ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: not a Stable-Baselines3 model zip (its data is not a mapping)")
    return data


def _read_weights(path: Path) -> dict[str, Any]:
    import torch

    try:
        with zipfile.ZipFile(path) as archive:
            raw = archive.read("policy.pth")
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except KeyError:
        raise UserError(f"{path}: the zip has no policy.pth") from None
    except Exception as exc:  # weights_only refuses anything but tensors and plain containers
        raise UserError(
            f"{path}: policy.pth is not plain tensors ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); {TRUST}"
        ) from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise UserError(f"{path}: policy.pth is not a state dict of tensors; {TRUST}")
    return state


def detect_algo(data: dict[str, Any]) -> str | None:
    """The algorithm that saved ``data``, from the module of its policy class; None if unknown."""
    policy_class = data.get("policy_class")
    module = policy_class.get("__module__", "") if isinstance(policy_class, dict) else ""
    if module.startswith("stable_baselines3.sac."):
        return "SAC"
    if module.startswith("stable_baselines3.dqn."):
        return "DQN"
    if module.startswith("stable_baselines3.td3."):
        # DDPG is TD3 with the policy delay and the target smoothing noise switched off.
        ddpg = data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0
        return "DDPG" if ddpg else "TD3"
    if module == "stable_baselines3.common.policies":  # the actor-critic policies of PPO and A2C
        return "PPO" if "clip_range" in data or "n_epochs" in data else "A2C"
    return None


def _policy_class(data: dict[str, Any]) -> tuple[str, str]:
    """(module, class name) of the saved policy class, from its readable fields."""
    entry = data.get("policy_class")
    if not isinstance(entry, dict):
        return "", ""
    init = str(entry.get("__init__", ""))
    match = re.match(r"<function (\w+)\.__init__ ", init)
    return str(entry.get("__module__", "")), match.group(1) if match else ""


# --- spaces from their readable fields ---------------------------------------------------------


@dataclass(frozen=True)
class Space:
    """What an expert needs of a gymnasium space: Box (shape, dtype, low, high) or Discrete (n)."""

    kind: str
    shape: tuple[int, ...]
    dtype: np.dtype
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    n: int = 0
    start: int = 0


def _space(entry: Any, name: str, path: Path) -> Space:
    kind = str(entry.get(":type:", "")) if isinstance(entry, dict) else ""
    try:
        if kind == "<class 'gymnasium.spaces.box.Box'>":
            shape = tuple(int(d) for d in entry["_shape"])
            dtype = np.dtype(str(entry["dtype"]))
            low, high = (_bound(entry, side, shape, dtype) for side in ("low", "high"))
            return Space("box", shape, dtype, low, high)
        if kind == "<class 'gymnasium.spaces.discrete.Discrete'>":
            return Space(
                "discrete",
                (),
                np.dtype(str(entry["dtype"])),
                n=int(entry["n"]),
                start=int(entry.get("start", 0)),
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(
            f"{path}: its {name} cannot be read from the zip's fields ({exc}); {TRUST}"
        ) from None
    raise UserError(
        f"{path}: its {name} is {kind or 'unreadable'}; only Box and Discrete spaces are "
        f"rebuilt without unpickling; {TRUST}"
    )


def _bound(entry: dict, side: str, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """A Box bound from its printed form: ``low_repr`` when all equal (``"-1.0"``), else ``low``
    (``"[-1. -1. -8.]"``); numpy's print of a long array elides values, which cannot be read."""
    for text in (entry.get(f"{side}_repr"), entry.get(side)):
        if not isinstance(text, str):
            continue
        if "..." in text:
            raise ValueError(f"{side} is printed with values left out")
        values = np.array(
            [float(v) for v in text.replace("[", " ").replace("]", " ").split()], dtype=dtype
        )
        if values.size == 1:
            return np.full(shape, values[0], dtype=dtype)
        if values.size == int(np.prod(shape)):
            return values.reshape(shape)
        raise ValueError(f"{side} has {values.size} values for shape {shape}")
    raise ValueError(f"no readable {side}")


# --- the policies ------------------------------------------------------------------------------


def _activation(data: dict[str, Any], default: str, path: Path) -> str:
    kwargs = _policy_kwargs(data, path)
    text = kwargs.get("activation_fn")
    if text is None:
        return default
    match = re.fullmatch(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>", str(text))
    if not match or match.group(1) not in _ACTIVATIONS:
        raise UserError(
            f"{path}: activation_fn {text} is not one of torch's plain activations; {TRUST}"
        )
    return match.group(1)


def _policy_kwargs(data: dict[str, Any], path: Path) -> dict[str, Any]:
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict):
        raise UserError(f"{path}: policy_kwargs is not readable; {TRUST}")
    kwargs = {k: v for k, v in kwargs.items() if not k.startswith(":")}
    if kwargs.get("use_sde") or kwargs.get("squash_output"):
        raise UserError(
            f"{path}: a gSDE policy (use_sde) is not rebuilt without unpickling; {TRUST}"
        )
    extractor = kwargs.get("features_extractor_class")
    if extractor is not None and "FlattenExtractor" not in str(extractor):
        raise UserError(
            f"{path}: features_extractor_class {extractor} is not rebuilt without "
            f"unpickling; {TRUST}"
        )
    unknown = sorted(
        set(kwargs) - _INERT_KWARGS - {"use_sde", "squash_output", "features_extractor_class"}
    )
    if unknown:
        raise UserError(
            f"{path}: policy_kwargs {', '.join(unknown)} are not rebuilt without unpickling; "
            f"{TRUST}"
        )
    return kwargs


def _mlp(
    state: dict[str, Any],
    prefix: str,
    activation: str,
    path: Path,
    *,
    latent: bool = False,
    squash: bool = False,
) -> Any:
    """``nn.Sequential`` of SB3's ``create_mlp`` from the Linear layers ``{prefix}{i}.weight``
    (i = 0, 2, 4, ...: an activation after each but the last, and after the last too for a
    ``latent`` body), optional Tanh after the last."""
    from torch import nn

    indices = sorted(
        int(m.group(1))
        for k in state
        if (m := re.fullmatch(re.escape(prefix) + r"(\d+)\.weight", k))
    )
    if not indices or indices != list(range(0, 2 * len(indices), 2)):
        raise UserError(f"{path}: {prefix.rstrip('.')} is not a plain MLP; {TRUST}")
    layers: list[nn.Module] = []
    for n, i in enumerate(indices):
        layers.append(_dense(state, f"{prefix}{i}"))
        if n < len(indices) - 1 or latent:
            layers.append(getattr(nn, activation)())
    if squash:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers).eval()


def _dense(state: dict[str, Any], prefix: str) -> Any:
    """The Linear layer ``{prefix}.weight`` / ``{prefix}.bias``."""
    import torch
    from torch import nn

    weight, bias = state[f"{prefix}.weight"], state.get(f"{prefix}.bias")
    linear = nn.Linear(weight.shape[1], weight.shape[0], bias=bias is not None)
    with torch.no_grad():
        linear.weight.copy_(weight)
        if bias is not None:
            linear.bias.copy_(bias)
    return linear


def _rebuild(family: str, state: dict[str, Any], activation: str, path: Path) -> tuple[Any, bool]:
    """(module mapping float observations to the deterministic action before post-processing,
    whether that is in [-1, 1] and is rescaled to the Box)."""
    from torch import nn

    def has(prefix: str) -> bool:
        return any(k.startswith(prefix) for k in state)

    if any("features_extractor." in k for k in state):
        raise UserError(
            f"{path}: its features extractor has weights (a CNN?): only MLP policies are "
            f"rebuilt without unpickling; {TRUST}"
        )
    try:
        if family == "SAC" and has("actor.mu."):
            body = (
                _mlp(state, "actor.latent_pi.", activation, path, latent=True)
                if has("actor.latent_pi.")
                else nn.Identity()
            )
            return nn.Sequential(body, _dense(state, "actor.mu"), nn.Tanh()), True
        if family == "TD3" and has("actor.mu."):
            return _mlp(state, "actor.mu.", activation, path, squash=True), True
        if family == "PPO" and has("action_net."):
            body = (
                _mlp(state, "mlp_extractor.policy_net.", activation, path, latent=True)
                if has("mlp_extractor.policy_net.")
                else nn.Identity()
            )
            return nn.Sequential(body, _dense(state, "action_net")), False
        if family == "DQN" and has("q_net.q_net."):
            return _mlp(state, "q_net.q_net.", activation, path), False
    except KeyError as exc:
        raise UserError(f"{path}: policy.pth lacks {exc}; {TRUST}") from None
    raise UserError(
        f"{path}: policy.pth does not hold the weights of SB3's {family} MLP policy; {TRUST}"
    )


class SB3Policy:
    """An SB3 MLP policy rebuilt as torch modules: ``expert(obs)`` is SB3's
    ``predict(obs, deterministic=True)``."""

    uses_privileged = False

    def __init__(
        self,
        net: Any,
        obs_space: Space,
        action_space: Space,
        *,
        algo: str,
        squashed: bool,
        normalize_images: bool,
    ) -> None:
        self.net, self.algo, self.squashed = net, algo, squashed
        self.observation_space, self.action_space = obs_space, action_space
        self.obs_shape, self.action_shape = obs_space.shape, action_space.shape
        self._images = normalize_images and _is_image(obs_space)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        import torch

        obs = np.asarray(inputs)
        if obs.shape[1:] != self.obs_shape:
            raise ValueError(f"expected observations (N, *{self.obs_shape}), got {obs.shape}")
        space = self.action_space
        if len(obs) == 0:
            return np.empty(
                (0, *self.action_shape), dtype=np.float32 if space.kind == "box" else space.dtype
            )
        x = torch.as_tensor(obs).float().reshape(len(obs), -1)
        if self._images:
            x = x / 255.0
        with torch.no_grad():
            out = self.net(x)
        if space.kind == "discrete":
            return out.argmax(dim=1).numpy().astype(space.dtype)
        actions = out.numpy().reshape(len(obs), *space.shape)
        assert space.low is not None and space.high is not None  # a Box's bounds
        if self.squashed:  # SB3's unscale_action, in numpy as SB3 does it
            return (space.low + 0.5 * (actions + 1.0) * (space.high - space.low)).astype(np.float32)
        return np.clip(actions, space.low, space.high).astype(np.float32)


def _is_image(space: Space) -> bool:
    return (
        space.kind == "box"
        and len(space.shape) == 3
        and space.dtype == np.uint8
        and bool(np.all(space.low == 0))
        and bool(np.all(space.high == 255))
    )


def _load_safe(file: Path, data: dict[str, Any], algo: str | None) -> SB3Policy:
    module, name = _policy_class(data)
    known = _POLICIES.get((module, name))
    if known is None:
        shown = f"{module}.{name}" if name else (module or "unknown")
        raise UserError(
            f"{file}: its policy class {shown} is not one of SB3's standard MLP policies "
            f"(SACPolicy, TD3Policy, ActorCriticPolicy, DQNPolicy); {TRUST}"
        )
    algos, default_activation = known
    found = detect_algo(data) or algos[0]
    if algo is not None and algo not in algos:
        raise UserError(
            f"{file}: SB3 {algo} cannot load it (the zip holds a {found} policy, {name})"
        )
    obs_space = _space(data.get("observation_space"), "observation space", file)
    action_space = _space(data.get("action_space"), "action space", file)
    if action_space.kind == "discrete" and action_space.start != 0:
        raise UserError(
            f"{file}: a Discrete action space starting at {action_space.start} (SB3 predicts "
            f"from 0); {TRUST}"
        )
    if obs_space.kind != "box":
        raise UserError(
            f"{file}: a {obs_space.kind} observation space is not rebuilt without unpickling; "
            f"{TRUST}"
        )
    activation = _activation(data, default_activation, file)
    normalize = _policy_kwargs(data, file).get("normalize_images", True) is not False
    net, squashed = _rebuild(algos[0], _read_weights(file), activation, file)
    expert = SB3Policy(
        net,
        obs_space,
        action_space,
        algo=algo or found,
        squashed=squashed,
        normalize_images=normalize,
    )
    _check_shapes(expert, file)
    return expert


def _check_shapes(expert: SB3Policy, path: Path) -> None:
    import torch

    n_in = int(np.prod(expert.obs_shape))
    space = expert.action_space
    n_out = space.n if space.kind == "discrete" else int(np.prod(space.shape))
    try:
        with torch.no_grad():
            out = expert.net(torch.zeros(1, n_in))
    except RuntimeError:
        raise UserError(
            f"{path}: the policy's input layer does not take the observation space's {n_in} values"
        ) from None
    if out.shape != (1, n_out):
        raise UserError(
            f"{path}: the policy gives {out.shape[1]} outputs; the action space needs {n_out}"
        )


# --- SB3's own loader, behind trust_pickle -----------------------------------------------------


def _algo_class(name: str) -> Any:
    import stable_baselines3  # imported here: torch + SB3 take seconds and most runs need neither

    return getattr(stable_baselines3, name)


def _load_model(algo: str, path: Path) -> Any:
    return _algo_class(algo).load(path, device="cpu", custom_objects=_CUSTOM_OBJECTS)


def _load_any(path: Path) -> tuple[str, Any]:
    """Try each algorithm in turn, for zips whose policy class is a custom one.

    The first that loads wins, so an A2C zip reads as PPO and a DDPG one as TD3: their
    deterministic actions are the same.
    """
    failures = []
    for algo in ALGOS:
        try:
            return algo, _load_model(algo, path)
        except Exception as exc:  # SB3 fails in many ways when the algorithm does not match
            failures.append(f"{algo}: {type(exc).__name__}: {exc}")
    tried = ", ".join(ALGOS)
    raise UserError(f"{path}: none of the SB3 algorithms {tried} loads it: " + "; ".join(failures))


class SB3Expert:
    """``expert(obs)`` maps ``(N, *obs_shape)`` to ``model.predict(obs, deterministic=True)``
    of a model SB3 itself loaded (``trust_pickle``)."""

    uses_privileged = False

    def __init__(self, model: Any, *, algo: str) -> None:
        self.model, self.algo = model, algo
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.obs_shape = tuple(self.observation_space.shape)
        self.action_shape = tuple(self.action_space.shape)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        obs = np.asarray(inputs)
        if obs.shape[1:] != self.obs_shape:
            raise ValueError(f"expected observations (N, *{self.obs_shape}), got {obs.shape}")
        dtype = np.float32 if self.action_space.dtype.kind == "f" else self.action_space.dtype
        if len(obs) == 0:
            return np.empty((0, *self.action_shape), dtype=dtype)
        # predict() puts the policy in eval mode (dropout off, batch-norm running statistics):
        # right for an expert's label, wrong for MC-dropout scoring (see REFERENCE.md, Pitfalls).
        actions, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(actions, dtype=dtype)


def _load_trusted(file: Path, data: dict[str, Any], algo: str | None) -> SB3Expert:
    algo = algo or detect_algo(data)
    if algo is None:
        found, model = _load_any(file)
        return SB3Expert(model, algo=found)
    try:
        model = _load_model(algo, file)
    except Exception as exc:  # wrong ALGO, a model from a newer SB3, a corrupt policy.pth, ...
        reason = f"{type(exc).__name__}: {exc}"
        raise UserError(f"{file}: SB3 {algo} cannot load it ({reason})") from None
    return SB3Expert(model, algo=algo)


# --- the entry point ---------------------------------------------------------------------------


def _parse_spec(spec: str | Path) -> tuple[str | None, Path]:
    """``ALGO:PATH`` -> (ALGO, PATH); a plain path -> (None, path)."""
    if isinstance(spec, str) and ":" in spec and not Path(spec).exists():
        algo, rest = spec.split(":", 1)
        if algo.upper() in ALGOS:
            return algo.upper(), Path(rest)
    return None, Path(spec)


def _resolve_file(path: Path) -> Path:
    if path.is_file():
        return path
    zipped = path.with_name(path.name + ".zip")  # SB3 itself appends .zip to a bare name
    if path.suffix != ".zip" and zipped.is_file():
        return zipped
    raise UserError(f"{path}: no such Stable-Baselines3 model file")


def load_sb3(
    path: str | Path, *, algo: str | None = None, trust_pickle: bool = False
) -> SB3Policy | SB3Expert:
    """Load an SB3 model zip (``PATH`` or ``ALGO:PATH``; ALGO one of ``ALGOS``) on CPU.

    Without ``trust_pickle`` nothing is unpickled and only SB3's standard MLP policies load;
    with it SB3's own loader reads the zip, which runs any code written into it.

    Usage (with a saved model; tests/test_sb3_expert.py runs it on models it trains)::

        expert = load_sb3("SAC:experts/halfcheetah_sac.zip")
        expert(np.zeros((4, 17))).shape  # (4, 6)
    """
    spec_algo, file = _parse_spec(path)
    algo = (algo or spec_algo or "").upper() or None
    if algo is not None and algo not in ALGOS:
        expected = ", ".join(ALGOS)
        raise UserError(f"{path}: unknown SB3 algorithm {algo!r} (expected one of {expected})")
    file = _resolve_file(file)
    data = _read_data(file)
    return _load_trusted(file, data, algo) if trust_pickle else _load_safe(file, data, algo)
