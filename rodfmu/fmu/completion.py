"""What pythonfmu (0.7) leaves out of an FMI 2.0 slave, supplied for RodFMU: the workarounds.

Kept apart from the slave so that the slave says only what RodFMU is, and so that each of
these can go when pythonfmu does it itself:

* **type-checked setters**: pythonfmu's ``set_real`` & co. call whatever setter a value
  reference has, so an fmi2SetReal on an Integer variable fails with "NoneType is not
  callable", and an unknown reference with a KeyError. :class:`CompletedSlave` refuses both
  with a message naming the variable and the right call;
* **a complete modelDescription**: units and quantities (UnitDefinitions), min/max,
  Enumerations (TypeDefinitions), start values written as the shortest text that reads back
  as the same number, outputs ``calculated`` with their InitialUnknowns and no direct
  feedthrough, the DefaultExperiment's numbers (:func:`complete_model_description`).

This module is a top-level module of a built FMU's ``resources/`` (like the loader): it
imports nothing of rodfmu.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Slave, Integer, Real, String

# attribute order as the FMI schema lists them (cosmetic; readers do not care)
ATTRIBUTE_ORDER = {k: i for i, k in enumerate(
    ("declaredType", "quantity", "unit", "displayUnit", "relativeQuantity", "min", "max",
     "nominal", "unbounded", "start", "derivative", "reinit"))}


def shortest(x) -> str:
    """Shortest text that reads back as the same number (0.0096, not 0.009599999999999999)."""
    return repr(int(x)) if isinstance(x, int) and not isinstance(x, bool) else repr(float(x))


class CompletedSlave(Fmi2Slave):
    """An ``Fmi2Slave`` whose setters check the variable's type and reference.

    A subclass provides ``refusal(message) -> Exception`` (what to raise) and may override
    ``type_name_of(var)``/``right_call_for(var)`` (an Enumeration is an Integer to pythonfmu).
    """

    def set_real(self, vrs, values):
        self._set_checked(Real, "fmi2SetReal", vrs, values)

    def set_integer(self, vrs, values):
        self._set_checked(Integer, "fmi2SetInteger", vrs, values)

    def set_boolean(self, vrs, values):
        self._set_checked(Boolean, "fmi2SetBoolean", vrs, values)

    def set_string(self, vrs, values):
        self._set_checked(String, "fmi2SetString", vrs, values)

    def _set_checked(self, kind, function, vrs, values):
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if var is None:
                raise self.refusal(f"{function}: no variable has value reference {vr}")
            if not isinstance(var, kind):
                raise self.refusal(f"{function} on {var.name}, which is of type "
                                   f"{self.type_name_of(var)}: use {self.right_call_for(var)}")
            var.setter(value)

    def refusal(self, message: str) -> Exception:
        return ValueError(message)

    def type_name_of(self, var) -> str:
        return type(var).__name__

    def right_call_for(self, var) -> str:
        return f"fmi2Set{type(var).__name__}"


def complete_model_description(root: Element, parameters, outputs, units: dict, experiment,
                               start_text) -> Element:
    """Complete pythonfmu's modelDescription ``root`` in place (and return it).

    ``parameters``/``outputs``: the variable tables (``name``, ``kind``, ``unit``,
    ``quantity``; parameters also ``lo``, ``hi``, ``choices``, ``type_name``,
    ``description``; outputs ``initial``: the names their initial value depends on);
    ``units``: unit name -> SI base-unit exponents; ``experiment``: (start, stop, step) [s];
    ``start_text(parameter)``: the start attribute of a parameter.
    """
    spec = {v.name: v for v in (*parameters, *outputs)}
    names = {p.name for p in parameters}
    index = {}                              # variable name -> 1-based index
    for i, sv in enumerate(root.find("ModelVariables"), 1):
        name = sv.get("name")
        index[name] = i
        v = spec[name]
        child = next(iter(sv))
        if name in names:
            child.set("start", start_text(v))
            if v.choices:
                child.tag = "Enumeration"
                child.set("declaredType", v.type_name)
        if v.kind is Real:
            for key, value in (("quantity", v.quantity), ("unit", v.unit)):
                if value is not None:
                    child.set(key, value)
        if name in names and not v.choices:
            for key, value in (("min", v.lo), ("max", v.hi)):
                if value is not None:
                    child.set(key, shortest(value))
        ordered = sorted(child.attrib.items(), key=lambda kv: ATTRIBUTE_ORDER.get(kv[0], 99))
        child.attrib.clear()
        child.attrib.update(ordered)
    _add_definitions(root, spec, parameters, units)
    found = root.find("DefaultExperiment")
    if found is not None:
        for key, value in zip(("startTime", "stopTime", "stepSize"), experiment):
            found.set(key, shortest(value))
    _model_structure(root, outputs, index)
    return root


def _add_definitions(root, spec, parameters, units):
    """UnitDefinitions and TypeDefinitions (Enumerations), where the schema wants them."""
    definitions = Element("UnitDefinitions")
    for name in sorted({v.unit for v in spec.values() if v.unit is not None}):
        unit = SubElement(definitions, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(e) for k, e in units[name].items()})
    types = Element("TypeDefinitions")
    for p in parameters:
        if p.choices:
            simple = SubElement(types, "SimpleType", name=p.type_name, description=p.description)
            enum = SubElement(simple, "Enumeration")
            for value, (item, text) in enumerate(p.choices, 1):
                SubElement(enum, "Item", name=item, value=str(value), description=text)
    # the schema's order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
    at = list(root).index(root.find("CoSimulation")) + 1
    root.insert(at, definitions)
    root.insert(at + 1, types)


def _model_structure(root, outputs, index):
    """Outputs without direct feedthrough, and InitialUnknowns with their dependencies."""
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    out = SubElement(structure, "Outputs")
    initial = SubElement(structure, "InitialUnknowns")
    for o in outputs:
        # a communication point's outputs come from the step before it: an input set
        # now acts from the next doStep on, so no output depends directly on an input
        SubElement(out, "Unknown", index=str(index[o.name]), dependencies="")
        SubElement(initial, "Unknown", index=str(index[o.name]),
                   dependencies=" ".join(str(index[n]) for n in sorted(o.initial, key=index.get)))
