"""Checkpoints and policy files keep loading, and presets keep their initial weights: for every network
option of conf/network crossed with what each learner of conf/learner asks of the network (C51's and
QR's atoms, IQN's tau embedding) and with the flags that change its layers (dueling, noisy, layer_norm),
the network's state_dict keys and shapes, in order, and its initial weights drawn from fixed seeds equal
those recorded below from the networks as they were before their torsos and heads were written apart.

Keys, shapes and draws (torch's CPU generator, the same on every machine) are portable, so the digests
are literal; what the networks compute from them is guarded by the characterisation test. And the seam
itself: a new torso is one class over ``QNetwork`` and gets every head."""

from __future__ import annotations

import hashlib
import itertools

import pytest
import torch
from omegaconf import OmegaConf

from conftest import CONF
from dqnrepro import registry
from dqnrepro.networks import QNetwork, quantile_values, sample_noise
from dqnrepro.seeding import torch_generators

N_ACTIONS = 3
SEEDS = [3, 7]  # two agents: each layer's draws agent by agent, from each agent's own generator
# each option's observations as its presets give them (CartPole's 4 numbers, MinAtar's state), Atari's
# frames cut to 44x44 (nature_cnn's convs leave 2x2 positions, not 7x7: a smaller fc layer, a shorter test)
OBS_SHAPES = {
    "mlp": (4,),
    "dueling_mlp": (4,),
    "nature_cnn": (4, 44, 44),
    "minatar_cnn": (10, 10, 4),
}
FLAGS = ("dueling", "noisy", "layer_norm")


def _network_options() -> dict[str, dict]:
    options = {}
    for option in OBS_SHAPES:  # mlp before dueling_mlp, whose networks it then names
        options[option] = OmegaConf.to_container(
            OmegaConf.load(CONF / "network" / f"{option}.yaml"), resolve=True
        )
    found = sorted(p.stem for p in (CONF / "network").glob("*.yaml"))
    assert found == sorted(OBS_SHAPES), "a new network option: give it an observation shape here"
    return options


def _learner_heads() -> dict[str, dict]:
    """What each learner option asks of the network ({}: one output per action), each distinct ask once."""
    heads: dict[str, dict] = {}
    for path in sorted((CONF / "learner").glob("*.yaml")):
        settings = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        learner = registry.lookup(settings.pop("_target_"), "learner")
        ask = learner.network_settings(**settings)
        if ask not in heads.values():
            heads[path.stem] = ask
    return heads


def _cases() -> dict[str, tuple[object, dict]]:
    """name -> (network class, keyword arguments) for every distinct network the configs can build."""
    cases, seen = {}, []
    heads = _learner_heads()
    for (option, settings), (learner, ask), flags in itertools.product(
        _network_options().items(), heads.items(), itertools.product([False, True], repeat=len(FLAGS))
    ):
        kwargs = {k: v for k, v in settings.items() if k != "_target_"}
        kwargs.update(dict(zip(FLAGS, flags, strict=True)), **ask)
        kwargs.update(obs_shape=OBS_SHAPES[option], n_actions=N_ACTIONS, num_agents=len(SEEDS))
        if kwargs in seen:  # mlp and dueling_mlp differ only in the dueling flag, which varies anyway
            continue
        seen.append(kwargs)
        on = [flag for flag, value in zip(FLAGS, flags, strict=True) if value] or ["plain"]
        cases[f"{option} {'+'.join(on)} {learner}"] = (
            registry.lookup(settings["_target_"], "network"),
            kwargs,
        )
    return cases


CASES = _cases()


def _digest(parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(part)
    return h.hexdigest()[:16]


def fingerprint(network: torch.nn.Module) -> tuple[str, str]:
    """(the state_dict's names and shapes in order, its values) as two short digests."""
    state = network.state_dict()
    keys = _digest(f"{name}:{tuple(t.shape)};".encode() for name, t in state.items())
    values = _digest(t.detach().contiguous().numpy().tobytes() for t in state.values())
    return keys, values


def build(name: str, init_generators=None) -> torch.nn.Module:
    cls, kwargs = CASES[name]
    gens = torch_generators(SEEDS, "network") if init_generators is None else init_generators
    return cls(init_generators=gens, **kwargs)


def default_generator_fingerprint(name: str) -> tuple[str, str]:
    """Built with no generators of its own (every agent from torch's default one, seeded 0): its values
    and the default generator's state after, which says how many draws initialisation took."""
    cls, kwargs = CASES[name]
    with torch.random.fork_rng():
        torch.manual_seed(0)
        network = cls(**kwargs)
        after = _digest([torch.get_rng_state().numpy().tobytes()])
    return fingerprint(network)[1], after


# Recorded from the networks before torsos and heads were written apart: (keys and shapes, values).
RECORDED: dict[str, tuple[str, str]] = {
    "mlp plain c51": ("9c345c55832523a9", "4b4944373f5de8fa"),
    "mlp layer_norm c51": ("9abb0a606cdc134c", "ea1cf4c5f010e6aa"),
    "mlp noisy c51": ("01ff94975eb99b40", "84292d297cb764e6"),
    "mlp noisy+layer_norm c51": ("c892ba4516276ce0", "3aa362b314c9f254"),
    "mlp dueling c51": ("94fa1f15acce745f", "4594cdfe35b231e7"),
    "mlp dueling+layer_norm c51": ("13f8c6f1f1fde5ae", "8dc2ec0615049f60"),
    "mlp dueling+noisy c51": ("f37df255a86ffc59", "fd1d9e3bb61b20f2"),
    "mlp dueling+noisy+layer_norm c51": ("ced99215122c5147", "181deea7a5cb7f54"),
    "mlp plain dqn": ("b3584eb177c2cfb9", "6c2ff15e09070039"),
    "mlp layer_norm dqn": ("82c6890b83daff14", "d2ff0460f46e3567"),
    "mlp noisy dqn": ("5fb98bf482507f6a", "d64441ccab574384"),
    "mlp noisy+layer_norm dqn": ("1e0d0f98f26de05a", "b4a3069dc074f46a"),
    "mlp dueling dqn": ("e885af64307c7810", "78c3010829c5fcf4"),
    "mlp dueling+layer_norm dqn": ("488e6b04d34edca8", "6d4a756444724c74"),
    "mlp dueling+noisy dqn": ("ab961a6f88fc897b", "c8757447f21810b7"),
    "mlp dueling+noisy+layer_norm dqn": ("dc55f52a206e3a31", "fb0ee001725593ee"),
    "mlp plain iqn": ("a23403bd21e768d4", "b8685db24ae31aec"),
    "mlp layer_norm iqn": ("54fd0d47a9abb145", "832e5cf2c1c0c31b"),
    "mlp noisy iqn": ("413d97ef9bec5df0", "7e730b38db6d32ea"),
    "mlp noisy+layer_norm iqn": ("8c2e5044237da5bb", "a64a1ee23fce3a99"),
    "mlp dueling iqn": ("8e216532f9e0f96b", "88d2e595b063207f"),
    "mlp dueling+layer_norm iqn": ("1977bf5185ac6cc6", "d48a95d2d552817f"),
    "mlp dueling+noisy iqn": ("d5d1af80ceef6763", "c1c64a383d966a9e"),
    "mlp dueling+noisy+layer_norm iqn": ("7cfb5fdf24de7851", "f49b7c8ac9eb8ba9"),
    "mlp plain qr": ("4cab6790f1197564", "b6d8cb1eb4ba4ef3"),
    "mlp layer_norm qr": ("5213ab88ae63df1c", "82e8802073e4d9fe"),
    "mlp noisy qr": ("b69ddebd7e2ff822", "13262f97e2f933b6"),
    "mlp noisy+layer_norm qr": ("2d8dcd4c845abe1e", "358c71118149da88"),
    "mlp dueling qr": ("2d66794c77866778", "7857fa7f7a06e665"),
    "mlp dueling+layer_norm qr": ("4aae4c61096e416c", "b618e37676e4660a"),
    "mlp dueling+noisy qr": ("cb17cacdcf137e78", "b3657e4e4baf4118"),
    "mlp dueling+noisy+layer_norm qr": ("e5444bf7719d8958", "b9c24ea9da79ac2f"),
    "nature_cnn plain c51": ("38070193a0650f02", "1ec420e512da1bff"),
    "nature_cnn layer_norm c51": ("e0ea9609d8bd9952", "bde71f2ae311874f"),
    "nature_cnn noisy c51": ("a8fa3e06ce21b9a3", "7e242df886154f3d"),
    "nature_cnn noisy+layer_norm c51": ("5b4321a788ba203e", "768d8093a5deefd6"),
    "nature_cnn dueling c51": ("0bdbed0b84772475", "09f6ca46b76f0ef5"),
    "nature_cnn dueling+layer_norm c51": ("3296f0cf39614efd", "5dafde70d0cd7fba"),
    "nature_cnn dueling+noisy c51": ("f5574f3171fa282e", "eac2c95c487c4078"),
    "nature_cnn dueling+noisy+layer_norm c51": ("b96c81aadbe2ad85", "a242c034a5c8f12a"),
    "nature_cnn plain dqn": ("518612d849e89428", "343ea35446ed5208"),
    "nature_cnn layer_norm dqn": ("0ab3769f1be759d9", "6d61c3c80dacc97f"),
    "nature_cnn noisy dqn": ("e8afdeef6f0837f4", "af88eca8ac98f1c8"),
    "nature_cnn noisy+layer_norm dqn": ("1c4407744087dc84", "617623b2075c56c8"),
    "nature_cnn dueling dqn": ("5abbf3aa18621db1", "14cc23979f0dd91b"),
    "nature_cnn dueling+layer_norm dqn": ("8a8219da1be8d783", "458bbe93f467636a"),
    "nature_cnn dueling+noisy dqn": ("bce8a54922731aad", "13eac70f5f746d59"),
    "nature_cnn dueling+noisy+layer_norm dqn": ("3b5e358aef97d4cf", "37f34e4f4f5e5730"),
    "nature_cnn plain iqn": ("f3306c3ac4723dfd", "fc8bbe084eacb60d"),
    "nature_cnn layer_norm iqn": ("ae2a68d9c31ea10c", "a0296505fbdf736f"),
    "nature_cnn noisy iqn": ("86034938c3e3279e", "d22cc45aa87be100"),
    "nature_cnn noisy+layer_norm iqn": ("388fd349b7200860", "0fb2607b54dc1706"),
    "nature_cnn dueling iqn": ("6163de214cb2468e", "bb44ce84602e9848"),
    "nature_cnn dueling+layer_norm iqn": ("4bfdd330015efbd7", "dbe92c812fdda9dc"),
    "nature_cnn dueling+noisy iqn": ("fa99526d587ece2f", "9d0c4ebbbd868fdc"),
    "nature_cnn dueling+noisy+layer_norm iqn": ("3d3eeaeaa97298b3", "b6c1312c6910c4b8"),
    "nature_cnn plain qr": ("9e9abad39e1c2290", "96594ddfb4675aaa"),
    "nature_cnn layer_norm qr": ("fa9d24feba7c3007", "d152602580c1717e"),
    "nature_cnn noisy qr": ("8265cbc6c97a2130", "52ca41f58ee85e10"),
    "nature_cnn noisy+layer_norm qr": ("3387d328b26f8bdc", "83158362cd73a6cd"),
    "nature_cnn dueling qr": ("759e9c9773584e84", "fee24386a4fdaafa"),
    "nature_cnn dueling+layer_norm qr": ("284b4b2b4b354a06", "d6be056db3c8fb31"),
    "nature_cnn dueling+noisy qr": ("3b9bbb18ef3d586f", "21ded88a18de255a"),
    "nature_cnn dueling+noisy+layer_norm qr": ("902b2f7b7032942c", "37a8d6a35f1507f9"),
    "minatar_cnn plain c51": ("bc16d88576db034b", "fb730c22cbb33c02"),
    "minatar_cnn layer_norm c51": ("2aca41608fec3f4f", "280d54588b3e248c"),
    "minatar_cnn noisy c51": ("9a65af49511f7368", "b65235159974e3ac"),
    "minatar_cnn noisy+layer_norm c51": ("52da5a8babe84caf", "c089d5b8f32eb76d"),
    "minatar_cnn dueling c51": ("6af9637a4c74a61a", "70cbbf4a8cdd92f3"),
    "minatar_cnn dueling+layer_norm c51": ("b45dbea08b2740af", "402a9b536d3a713f"),
    "minatar_cnn dueling+noisy c51": ("02b3bdaeec28431b", "5cff83494ffe4ff5"),
    "minatar_cnn dueling+noisy+layer_norm c51": ("6f60c988996c48f7", "a1525fe2aed7edb1"),
    "minatar_cnn plain dqn": ("8aac5658b94619b4", "30ad8f44ff4a9a61"),
    "minatar_cnn layer_norm dqn": ("e481accb4b2bed65", "22c6a40c10a941ae"),
    "minatar_cnn noisy dqn": ("3969c7502ecccd2a", "f26c0e2a1bda29b9"),
    "minatar_cnn noisy+layer_norm dqn": ("a9fc8c91e4c355fe", "7585ae5c36fb9821"),
    "minatar_cnn dueling dqn": ("d7f90c9fd4ce07d3", "0ede141b267e3c1f"),
    "minatar_cnn dueling+layer_norm dqn": ("a5f010260625735a", "53dd6c2bb07cfa0d"),
    "minatar_cnn dueling+noisy dqn": ("b8a3a066567da8c1", "6a5c3a15865ea702"),
    "minatar_cnn dueling+noisy+layer_norm dqn": ("505e4bfd26d86c57", "1fc90b3fc3678d5d"),
    "minatar_cnn plain iqn": ("6e86535f841c70a8", "66d88cd9c2073f8a"),
    "minatar_cnn layer_norm iqn": ("d16fde3976354dde", "55f533b993e02851"),
    "minatar_cnn noisy iqn": ("2a9eeb1407c8ed49", "3c4d100c3d1ed971"),
    "minatar_cnn noisy+layer_norm iqn": ("30ca19e889f79f43", "af9ff870d1cb0498"),
    "minatar_cnn dueling iqn": ("5a6a34b60296ce64", "448306fed2a69f6d"),
    "minatar_cnn dueling+layer_norm iqn": ("a7bb40ed1142ffa3", "0ccde0b71ba15de6"),
    "minatar_cnn dueling+noisy iqn": ("15fa76581e3263ce", "4124a446d77ca70e"),
    "minatar_cnn dueling+noisy+layer_norm iqn": ("f84dbf2ca5721f30", "c19173eb0198fdcb"),
    "minatar_cnn plain qr": ("e41fe4f6435fe3e0", "27f4a75cfbc21741"),
    "minatar_cnn layer_norm qr": ("1165b08161576c11", "01b46e9228833a9c"),
    "minatar_cnn noisy qr": ("ee1b64ebab0a6175", "0ccef1148bc6299d"),
    "minatar_cnn noisy+layer_norm qr": ("439b0bb9e98c52ad", "2b1c25d44e51638e"),
    "minatar_cnn dueling qr": ("c3df1c3b3912b736", "d70bbd77bf1bee7f"),
    "minatar_cnn dueling+layer_norm qr": ("dbd8e1d632b5b441", "c8e961ac6f7c9a6f"),
    "minatar_cnn dueling+noisy qr": ("93ded30483d3fc72", "615bbe2e331542c9"),
    "minatar_cnn dueling+noisy+layer_norm qr": ("8ba72050f4d45845", "e116eb76ef986236"),
}
RECORDED_DEFAULT_GENERATOR: dict[str, tuple[str, str]] = {
    "mlp plain dqn": ("d6a740f399a27485", "8313c52d1a29ab40"),
    "mlp dueling+noisy+layer_norm c51": ("61cb40034ac587da", "6bde6a88da612e4b"),
    "mlp noisy iqn": ("d8d3a85984db940d", "96903b0313986ec3"),
    "nature_cnn plain dqn": ("bfe8fbe5d2291c5b", "1b14d809bdef0d4b"),
    "nature_cnn dueling+noisy+layer_norm c51": ("50cb8b5d156c8acc", "f0c71f8393dc5706"),
    "nature_cnn noisy iqn": ("df1c3d64ab9f5651", "b66a450f5332df05"),
    "minatar_cnn plain dqn": ("022a9ff56a033333", "269556655f8049d1"),
    "minatar_cnn dueling+noisy+layer_norm c51": ("44b121985347de15", "469886f622b5a0bb"),
    "minatar_cnn noisy iqn": ("0c812d8511161720", "563a87faa4001f69"),
}


def test_the_cases_cover_every_option_learner_and_flag():
    assert len(CASES) == 3 * len(_learner_heads()) * 2 ** len(FLAGS) and sorted(CASES) == sorted(RECORDED)


@pytest.mark.parametrize("name", sorted(CASES))
def test_state_dict_keys_shapes_and_initial_weights_are_those_recorded(name):
    network = build(name)
    # the parameters in state_dict order: flatten_parameters lays them out so, checkpoints list them so
    assert [n for n, _ in network.named_parameters()] == list(network.state_dict())
    assert fingerprint(network) == RECORDED[name]


@pytest.mark.parametrize("name", sorted(RECORDED_DEFAULT_GENERATOR))
def test_without_generators_the_draws_from_the_default_one_are_those_recorded(name):
    assert default_generator_fingerprint(name) == RECORDED_DEFAULT_GENERATOR[name]


class _OneLayerTorso(QNetwork):
    """A torso written as a new one would be: its setting, its layers, its features, then the head."""

    def __init__(self, obs_shape, n_actions, num_agents=1, init_generators=None, width: int = 6, **head):
        super().__init__(n_actions, num_agents, **head)
        self.layer = self.kind.linear(obs_shape[0], width)
        self.add_head(width, width, init_generators)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.activation(self.layer(obs))


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("ask", [{}, {"atoms": 5}, {"tau_embedding_dim": 4}], ids=["q", "atoms", "iqn"])
def test_a_new_torso_is_one_class_and_takes_every_head(dueling, ask):
    gens = torch_generators(SEEDS, "network")
    net = _OneLayerTorso(
        (4,), N_ACTIONS, len(SEEDS), gens, dueling=dueling, noisy=True, layer_norm=True, **ask
    )
    obs, taus = torch.randn(len(SEEDS), 8, 4), torch.rand(len(SEEDS), 8, 3)
    atoms = ask.get("atoms", 1)
    assert net(obs).shape == (len(SEEDS), 8, N_ACTIONS, *([atoms] if atoms > 1 else []))
    head = ["head.value_hidden", "head.value_out", "head.advantage_hidden", "head.advantage_out"]
    head = head if dueling else ["hidden", "head"]
    norms = ["head.value_norm", "head.advantage_norm"] if dueling else ["hidden_norm"]
    iqn = ["tau_embedding"] if ask.get("tau_embedding_dim") else []
    # the torso's layers, then the head's under the names the options' heads have, IQN's embedding last
    layers = list(dict.fromkeys(name.rsplit(".", 1)[0] for name in net.state_dict()))
    assert layers == ["layer", *head, *norms, *iqn]
    if iqn:
        assert quantile_values(net, obs, taus).shape == (len(SEEDS), 8, N_ACTIONS, 3)
    sample_noise(net, torch_generators(SEEDS, "noise"))  # the new torso's layer is noisy too
    assert net.layer.noise_in is not None


def test_a_torso_and_a_head_cannot_share_a_layer_name():
    class Clash(QNetwork):
        def __init__(self):
            super().__init__(N_ACTIONS, 1)
            self.hidden = self.kind.linear(4, 6)  # the name of the Q head's hidden layer
            self.add_head(6, 6, None)

    with pytest.raises(ValueError, match="'hidden' has the name of one of the torso's"):
        Clash()
