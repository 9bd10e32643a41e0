"""ReleasingLRU (server/render/lru.py): what leaves the cache, evicted or cleared, is released once; what
stays is not; a lookup makes an entry the most recently used."""

from __future__ import annotations

from server.render.lru import ReleasingLRU


class Obj:
    def __init__(self, name: str):
        self.name, self.released = name, 0

    def release(self) -> None:
        self.released += 1


def test_evicts_the_least_recently_used_and_releases_it():
    cache = ReleasingLRU(2)
    a, b, c = Obj("a"), Obj("b"), Obj("c")
    cache["a"], cache["b"] = a, b
    assert cache.get("a") is a  # a is now the most recently used
    cache["c"] = c
    assert set(cache) == {"a", "c"} and (a.released, b.released, c.released) == (0, 1, 0)
    cache.clear()
    assert len(cache) == 0 and (a.released, b.released, c.released) == (1, 1, 1)


def test_custom_release_for_compound_entries():
    released = []
    cache = ReleasingLRU(1, release=lambda entry: released.append(entry[1]))
    cache["x"] = (Obj("x"), "box-x")
    cache["y"] = (Obj("y"), "box-y")
    assert released == ["box-x"] and cache["y"][1] == "box-y"
