"""ROS 2 names for trace topics, message types and fields.

Foxglove and the ROS 2 ``rosidl`` parser (``rosidl_adapter.parser``, vendored
in ``mcap_ros2._vendor``) reject a ``ros2msg`` schema unless

- its type is ``package/msg/Name`` with ``package`` in lower snake case
  (``PACKAGE_PATTERN``) and ``Name`` in CamelCase (``^[A-Z][A-Za-z0-9]*$``);
- every field name is lower snake case (``FIELD_PATTERN``: a lowercase
  letter first, then lowercase letters, digits and single underscores, no
  underscore at the end);
- no two fields share a name.

A ROS 2 topic is ``/`` followed by tokens joined by ``/``, each token letters,
digits and underscores, not starting with a digit, with no ``__``
(``TOPIC_TOKEN_PATTERN``, the ROS 2 design article's rules).

Port and block names are anything an FMU or a system file says (``X``,
``q[1]``, ``tipAccel.n``, ``lqg-2``), so the writer maps them:

``snake_case(name)``
    1. split camelCase words with ``_`` (``tipAccel`` -> ``tip_Accel``,
       ``XMLFile`` -> ``XML_File``);
    2. spell accented letters without their accents (``Ä`` -> ``A``) and
       lowercase;
    3. turn every other character that is not ``a-z 0-9`` into ``_``, collapse
       runs of ``_`` and strip them at both ends;
    4. prefix ``f_`` (fields) or ``t_`` (topic tokens) if nothing is left or the
       result starts with a digit.

    ``X`` -> ``x``, ``q[1]`` -> ``q_1``, ``tipAccel.n`` -> ``tip_accel_n``,
    ``Y__z_`` -> ``y_z``, ``_a`` -> ``a``, ``9lives`` -> ``f_9lives``,
    ``ÄÖ`` -> ``ao``.

``field_names(ports)``
    A port name that is already valid keeps itself; the others, in port
    order, get ``snake_case(name)``, or ``snake_case(name)_2``, ``_3``, ...
    when that is taken.  So ports ``X, x`` become ``x_2, x``.  The result
    depends only on the list of ports: the same ports always get the same
    names, and no two get the same one.

``topic_names(topics)``
    The same for topics, token by token (a valid token keeps itself, capitals
    included; the others get ``snake_case``), numbered on the first token:
    ``/lqg-2/outputs`` -> ``/lqg_2/outputs``.

``message_names(ros_topics)``
    ``cosim_msgs/msg/`` and the CamelCase of the topic's words:
    ``/plant/outputs`` -> ``PlantOutputs``, ``/lqg_2/outputs`` ->
    ``Lqg2Outputs``; ``2``, ``3``, ... appended if two channels would share
    one.

The writer keeps the original names in each channel's metadata (see
``traces.writer``), and ``traces.read`` gives them back.
"""
import re
import unicodedata

PACKAGE_PATTERN = re.compile(r"^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$")
FIELD_PATTERN = PACKAGE_PATTERN
TOPIC_TOKEN_PATTERN = re.compile(r"^(?!.*__)[A-Za-z][A-Za-z0-9_]*$")

#: The package of every trace message type.
PACKAGE = "cosim_msgs"

_CAMEL_BOUNDARY = re.compile(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])")


def split_port(name):
    """``(block, port)`` of a ``"block.port"`` name, the one parser for the diagram, the
    system files and the traces: the block is what comes before the first dot (block
    names have none), the port the rest, dots and all (``"plant.tipAccel.n"`` ->
    ``("plant", "tipAccel.n")``, a vendor's dotted variable)."""
    block, dot, port = name.partition(".")
    if not dot or not block or not port:
        raise ValueError(f"'{name}' is not of the form 'block.port'.")
    return block, port


def is_valid_field(name):
    """True if ``name`` is a valid ROS 2 field name (``FIELD_PATTERN``)."""
    return FIELD_PATTERN.fullmatch(name) is not None


def is_valid_topic_token(token):
    """True if ``token`` may stand between two ``/`` of a ROS 2 topic name."""
    return TOPIC_TOKEN_PATTERN.fullmatch(token) is not None


def snake_case(name, prefix="f"):
    """``name`` in lower snake case (steps 1-4 of the module docstring)."""
    words = _CAMEL_BOUNDARY.sub("_", name)
    # NFKD splits "Ä" into "A" and a combining diaeresis, which the ASCII step drops.
    ascii_only = unicodedata.normalize("NFKD", words).encode("ascii", "ignore").decode()
    snake = re.sub(r"[^a-z0-9]+", "_", ascii_only.lower()).strip("_")
    return snake if snake[:1].isalpha() else f"{prefix}_{snake}".rstrip("_")


def unique_names(names, valid, convert, numbered=lambda base, number: f"{base}_{number}"):
    """``{name: new name}``: valid names unchanged, the others converted, numbered on clashes.

    Parameters
    ----------
    names : list of str
        Distinct names, in the order that decides who gets a number.
    valid : callable
        ``valid(name)`` is True for a name that may stay as it is.
    convert : callable
        ``convert(name)`` is a valid name.
    numbered : callable
        ``numbered(converted, 2)`` is the valid name to try after ``converted``.
    """
    mapping = {n: n for n in names if valid(n)}
    taken = set(mapping)
    for name in names:
        if name in mapping:
            continue
        candidate, number = convert(name), 1
        while candidate in taken:
            number += 1
            candidate = numbered(convert(name), number)
        mapping[name] = candidate
        taken.add(candidate)
    return {n: mapping[n] for n in names}


def field_names(ports):
    """``{port: ROS 2 field name}`` for the ports of one channel, in port order."""
    return unique_names(ports, is_valid_field, snake_case)


def topic_names(topics):
    """``{topic: ROS 2 topic}``, in channel order; a clash is numbered on the first token,
    where the block name is (``/lqg-2/outputs``, ``/lqg_2/outputs`` -> ``/lqg_2_2/outputs``,
    ``/lqg_2/outputs``)."""
    def convert(topic):
        tokens = [t for t in topic.split("/") if t] or ["channel"]
        return "/" + "/".join(t if is_valid_topic_token(t) else snake_case(t, "t") for t in tokens)

    def numbered(topic, number):
        first, slash, rest = topic[1:].partition("/")
        return f"/{first}_{number}{slash}{rest}"
    return unique_names(topics, lambda t: convert(t) == t, convert, numbered)


def message_names(ros_topics):
    """``{ROS 2 topic: cosim_msgs/msg/<Name>}``, Name the CamelCase of the topic's words
    (``/plant/outputs`` -> ``PlantOutputs``), numbered on clashes (``PlantOutputs2``)."""
    def convert(topic):
        words = [w for t in topic.split("/") if t for w in snake_case(t, "t").split("_")]
        return f"{PACKAGE}/msg/" + "".join(w.capitalize() for w in words)
    return unique_names(ros_topics, lambda t: False, convert,
                        lambda name, number: f"{name}{number}")
