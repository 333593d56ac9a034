"""One way to open a link: the run file's [link] type and profile name a host link (caic.links)
and an emulation of its drives (caic.emulations, firmware_sim's), both entry points; nothing
else picks them. What runs a processor-in-the-loop controller is found the same way (caic.targets)."""
import dataclasses
import pathlib

import pytest

from caic.drivers import Link, links
from caic.run_file import LINKS, load_run

RIGS = pathlib.Path(__file__).resolve().parent.parent / "firmware_sim" / "rigs"


def accepted_keys() -> set:
    """Every (type, profile) the run file's schema accepts, as the factory's keys."""
    keys = set()
    for kind, cls in LINKS.items():
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if "profile" in fields:
            keys |= {f"{kind}:{p}" for p in fields["profile"].metadata["check"].choices}
        else:
            keys.add(kind)
    return keys


def test_every_link_a_run_file_accepts_has_a_host_link_and_an_emulation_registered():
    keys = accepted_keys()
    assert keys == {"can:caic", "can:epos4", "serial"}
    for k in keys:
        host = links.host_link(k)
        assert issubclass(host, Link) and callable(host.from_run_file), k
        assert host.__module__.startswith("caic."), k   # the host's side is the controller package's
        assert links.emulation(k).__module__.startswith("firmware_sim."), k
    # nothing registered that no run file can name (but the plant in this process)
    assert set(links.registered(links.LINKS)) == keys | {"direct"}
    assert set(links.registered(links.EMULATIONS)) == keys


def test_every_shipped_run_file_names_a_registered_link():
    files = sorted(RIGS.glob("run_*.toml"))
    assert files
    for path in files:
        k = links.key(load_run(path).link)
        assert k in links.registered(links.LINKS) and k in links.registered(links.EMULATIONS), (path, k)


@pytest.mark.parametrize("find", [links.host_link, links.emulation])
def test_the_factory_refuses_an_unknown_link_naming_it_and_what_is_registered(find):
    with pytest.raises(LookupError) as err:
        find("can:nope")
    text = str(err.value)
    assert "'can:nope'" in text
    assert "registered: can:caic, can:epos4" in text and "serial" in text


def test_connect_asks_the_factory_before_it_starts_anything():
    """A profile the factory does not know (one the schema would refuse: set past it) stops connect
    with the factory's message, before a plant or a bus exists."""
    from caic.experiments import hardware, section6
    rf = load_run(RIGS / "run_virtual.toml")
    rf = dataclasses.replace(rf, link=dataclasses.replace(rf.link, profile="nope"))
    with pytest.raises(LookupError, match=r"'can:nope'.*registered: can:caic, can:epos4"):
        with hardware.connect(rf, section6.load(rf.rig_path)):
            pass


def test_every_target_runner_is_registered_and_the_emulated_target_is_firmware_sims():
    from caic.pil import PROGRAMS
    assert set(links.registered(links.TARGETS)) == set(PROGRAMS)
    assert links.target("host").__module__ == "caic.pil"   # the host's build of the C: the controller's
    m4f = links.target("m4f")
    assert m4f.__module__.startswith("firmware_sim.") and m4f.counted   # qemu: the emulator's


def test_the_factory_refuses_an_unknown_target_naming_it_and_what_is_registered():
    with pytest.raises(LookupError, match=r"'nope'.*'caic.targets'.*registered: host, m4f"):
        links.target("nope")
