"""The one YAML loader of files someone else wrote: :func:`load_yaml` with
:class:`BoundedLoader` (a run's ``config.yaml``, hyperparameter and search-space files, RL Zoo's
``config.yml`` and ``args.yml``), safe YAML whose aliases are bounded."""

from __future__ import annotations

import yaml

#: The most YAML nodes the aliases (``*name``, and ``<<: *name`` merges) of one document may add
#: by repeating what they name: a file whose aliases would expand past it (a "billion laughs"
#: alias bomb, or an alias inside the very node it names) is refused before anything is built
#: from it. The project's own files use a handful of aliases (``yaml.safe_dump`` writes one
#: where two keys share an object).
MAX_YAML_ALIAS_NODES = 10_000

#: How deep the sequences and mappings of one document may nest: the project's files nest a
#: few levels; a deeper one (``[[[...]]]`` 50000 times, no alias) is refused as it is read, not a
#: RecursionError from PyYAML's recursive composer.
MAX_YAML_DEPTH = 100


class YAMLAliasBomb(yaml.YAMLError):
    """A YAML document whose aliases expand past :data:`MAX_YAML_ALIAS_NODES` (or into themselves)."""


class YAMLTooDeep(yaml.YAMLError):
    """A YAML document nested deeper than :data:`MAX_YAML_DEPTH`."""


class BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that counts what its aliases expand to (:data:`MAX_YAML_ALIAS_NODES`)
    and how deep its nodes nest (:data:`MAX_YAML_DEPTH`).

    The one loader of every YAML file the project reads that someone else may have written (a
    run's ``config.yaml``, hyperparameter and search-space files, RL Zoo's ``config.yml`` and
    ``args.yml``): :func:`load_yaml`. The size of a node (1 per scalar, sequence or mapping,
    plus its children's) is computed once when it is complete, so counting costs as much as
    reading.
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._sizes: dict[int, int] = {}
        self._expanded = 0
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            anchor = self.peek_event().anchor
            target = self.anchors.get(anchor)
            if target is not None:
                size = self._sizes.get(id(target))
                if size is None:
                    raise YAMLAliasBomb(f"the alias *{anchor} lies inside the node it names "
                                        "(a document that never ends); refused")
                self._expanded += size
                if self._expanded > MAX_YAML_ALIAS_NODES:
                    raise YAMLAliasBomb(f"its aliases expand past {MAX_YAML_ALIAS_NODES} nodes (an "
                                        "alias bomb?); refused")
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            raise YAMLTooDeep(f"it nests deeper than MAX_YAML_DEPTH = {MAX_YAML_DEPTH} levels; refused")
        node = super().compose_node(parent, index)
        self._depth -= 1
        if id(node) not in self._sizes:
            if isinstance(node, yaml.MappingNode):
                children = [item for pair in node.value for item in pair]
            elif isinstance(node, yaml.SequenceNode):
                children = node.value
            else:
                children = []
            self._sizes[id(node)] = 1 + sum(self._sizes.get(id(child), 1) for child in children)
        return node


def load_yaml(text: str, loader: type[BoundedLoader] = BoundedLoader):
    """``text`` read as safe YAML by ``loader`` (:class:`BoundedLoader` or a subclass).

    Raises:
        yaml.YAMLError: for invalid YAML, :class:`YAMLAliasBomb` for aliases past the bound, or
            :class:`YAMLTooDeep` for nesting past :data:`MAX_YAML_DEPTH`.
    """
    return yaml.load(text, Loader=loader)  # noqa: S506  (a SafeLoader subclass)
