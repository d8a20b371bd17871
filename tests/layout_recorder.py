"""A stand-in for Blender's ``UILayout`` that records what a panel's draw function lays out.

Headless bpy has no window to draw into, so a panel's ``draw`` cannot be called with a real
layout. :class:`Layout` takes its place: it offers the ``UILayout`` calls the add-on uses —
``row``, ``column``, ``box``, ``split``, ``prop``, ``operator``, ``label``, ``separator`` and the
layout attributes (``active``, ``use_property_split``, ``scale_y``, …) — and records them as a
tree. It checks calls the way Blender does (keyword names against the RNA function's
parameters, attribute names against ``UILayout``'s, operator properties against the operator's
RNA), and looks up what Blender would show (a property's UI name, tooltip, value, enum items;
an operator's label and description) from the real RNA. It computes no geometry and draws
nothing: sizes and pixels are left to whoever reads the tree (tools/docs_pictures.py).

Example::

    root = record_panel(bpy.types.RADIOSITY_PT_render, bpy.context)
    for item in root.walk(Prop):
        print(item.name, item.display, item.active)
    print(root.dump())

Blender's rules this follows (source/blender/editors/interface/interface_layout.cc):
``use_property_split``, ``use_property_decorate``, ``alert``, ``emboss`` and
``operator_context`` are copied from the parent when a sub-layout is created, and read when an
item is added; ``active``, ``enabled`` and ``scale_x``/``scale_y`` apply, with their final
values, to everything below the layout (:attr:`Item.active` resolves that). A column's
``heading`` goes to the first property below it that leaves its label column free (a checkbox,
under ``use_property_split``); :meth:`Layout.unused_headings` lists headings Blender would never
draw. An unknown operator gives ``None`` (and a greyed button in Blender), so ``.preset = ...``
on it fails as it would in Blender. What this does not reproduce: sizes, clipping, icons,
units other than lengths, and ``UILayout`` calls not listed above (they raise
NotImplementedError rather than record something wrong).
"""
import math
from dataclasses import dataclass, field
from typing import Optional

import bpy

#: UILayout attributes a draw function may set (checked against the RNA at first use).
_LAYOUT_DEFAULTS = {"active": True, "active_default": False, "activate_init": False,
                    "operator_context": "INVOKE_DEFAULT", "enabled": True, "alert": False,
                    "alignment": "EXPAND", "scale_x": 1.0, "scale_y": 1.0, "ui_units_x": 0.0,
                    "ui_units_y": 0.0, "emboss": "NORMAL", "use_property_split": False,
                    "property_split_factor": 0.0, "use_property_decorate": False}
#: Copied from the parent when a sub-layout is created (ui_litem_init_from_parent).
_INHERITED = ("use_property_split", "use_property_decorate", "alert", "emboss", "operator_context")


def _rna_function(name):
    return bpy.types.UILayout.bl_rna.functions[name]


def _bind(fname, args, kwargs):
    """The arguments of UILayout.<fname> as a dict, checked like Blender's RNA call does:
    positional in parameter order, keywords by name, required ones present."""
    params = [p for p in _rna_function(fname).parameters if not p.is_output]
    names = [p.identifier for p in params]
    if len(args) > len(names):
        raise TypeError(f"UILayout.{fname}(): takes at most {len(names)} arguments, got {len(args)}")
    bound = dict(zip(names, args))
    for key, value in kwargs.items():
        if key not in names:
            raise TypeError(f"UILayout.{fname}(): was called with invalid keyword argument "
                            f"\"{key}\" (parameters: {', '.join(names)})")
        if key in bound:
            raise TypeError(f"UILayout.{fname}(): argument \"{key}\" given twice")
        bound[key] = value
    missing = [p.identifier for p in params if p.is_required and p.identifier not in bound]
    if missing:
        raise TypeError(f"UILayout.{fname}(): required parameter \"{missing[0]}\" not given")
    return bound


# -- how Blender shows a value ----------------------------------------------------------------
_UNIT_SYMBOLS = {"METERS": "m", "CENTIMETERS": "cm", "MILLIMETERS": "mm", "KILOMETERS": "km",
                 "MICROMETERS": "µm"}
_UNIT_SCALE = {"METERS": 1.0, "CENTIMETERS": 100.0, "MILLIMETERS": 1000.0, "KILOMETERS": 1e-3,
               "MICROMETERS": 1e6}


def _float_precision(prec, value):
    """More decimals for small values so 0.00001 does not read 0.00 (UI_calc_float_precision)."""
    value = abs(value)
    if 1e-6 < value < 10.0 ** -prec:
        prec = max(prec, min(6, -math.floor(math.log10(value)) + 2))
    return max(0, min(6, prec))


def _length(value, prec, scene):
    """A length as the scene's units show it (unit.cc, unit_as_string): the property's
    precision less the integer digits, trailing zeros stripped, the unit appended. Imperial
    and adaptive units are not reproduced (shown in metres)."""
    units = scene.unit_settings if scene is not None else None
    key = units.length_unit if units is not None and units.system == "METRIC" else "METERS"
    key = key if key in _UNIT_SYMBOLS else "METERS"
    v = value * (units.scale_length if units is not None else 1.0) * _UNIT_SCALE[key]
    digits = 0 if v == 0 else math.floor(math.log10(abs(v))) + 1
    text = f"{v:.{max(0, min(6, prec - digits))}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return f"{text} {_UNIT_SYMBOLS[key]}"


def display_value(data, rna_prop, scene=None):
    """The text Blender shows in a property's button: an enum item's name, a number with its
    precision and percent sign or length unit, a string as is; None for booleans (a
    checkbox). Units other than lengths are shown as plain numbers."""
    value = getattr(data, rna_prop.identifier)
    kind = rna_prop.type
    if kind == "BOOLEAN":
        return None
    if kind == "ENUM":
        if rna_prop.is_enum_flag:
            return ", ".join(rna_prop.enum_items[v].name for v in sorted(value))
        item = rna_prop.enum_items.get(value)
        return item.name if item is not None else str(value)
    if kind == "INT":
        suffix = {"PERCENTAGE": "%", "PIXEL": " px"}.get(rna_prop.subtype, "")
        return f"{value}{suffix}"
    if kind == "FLOAT":
        if getattr(rna_prop, "array_length", 0):
            return ", ".join(f"{v:.{_float_precision(rna_prop.precision, v)}f}" for v in value)
        if rna_prop.unit == "LENGTH":
            return _length(value, rna_prop.precision, scene)
        prec = _float_precision(rna_prop.precision, value)
        if rna_prop.subtype == "PERCENTAGE":
            return f"{value:.{prec}f}%"
        if rna_prop.subtype == "PIXEL":
            return f"{value:.{prec}f} px"
        return f"{value:.{prec}f}"
    if kind == "STRING":
        return value
    return str(value)


# -- the recorded tree ------------------------------------------------------------------------
def _layouts_up(layout):
    """``layout`` and the layouts above it, innermost first."""
    while layout is not None:
        yield layout
        layout = layout.parent


@dataclass
class Item:
    """Something added to a layout; ``parent`` is the layout it was added to."""

    parent: "Layout" = field(repr=False)
    #: The layout's inherited flags when the item was added.
    use_property_split: bool = False
    use_property_decorate: bool = False
    alert: bool = False

    @property
    def active(self):
        """False when a layout above the item was made inactive (Blender draws it greyed)."""
        return self.parent.is_active

    @property
    def enabled(self):
        return self.parent.is_enabled

    @property
    def scale_y(self):
        """The product of the ``scale_y`` of the layouts above the item."""
        return self.parent.total_scale_y

    def path(self):
        """The layouts from the root down to the one holding this item."""
        return list(_layouts_up(self.parent))[::-1]


@dataclass
class Prop(Item):
    """``layout.prop(data, name, ...)`` with what Blender would show for it."""

    data: object = None
    name: str = ""
    #: False when ``data`` has no such property (Blender shows "property not found").
    found: bool = False
    text: Optional[str] = None         # the text given, or None: Blender shows ui_name
    icon: str = "NONE"
    options: dict = field(default_factory=dict)   # expand, slider, toggle, icon_only, …
    ui_name: str = ""
    description: str = ""
    type: str = ""                     # BOOLEAN, INT, FLOAT, STRING, ENUM, POINTER, …
    subtype: str = ""
    unit: str = ""
    value: object = None
    display: Optional[str] = None      # the value's text in the button (None: a checkbox)
    enum_items: tuple = ()             # ((identifier, name, description), …)
    heading: str = ""                  # a column's heading this property carries

    @property
    def label(self):
        """The property's label text (the left column under use_property_split)."""
        return self.ui_name if self.text is None else self.text


@dataclass
class Operator(Item):
    """``layout.operator(idname, ...)``; ``properties`` holds what the caller assigned."""

    idname: str = ""
    registered: bool = False
    text: Optional[str] = None         # the text given, or None: Blender shows bl_label
    icon: str = "NONE"
    options: dict = field(default_factory=dict)
    bl_label: str = ""
    description: str = ""              # the class docstring (Blender's tooltip)
    properties: Optional["OperatorProperties"] = None

    @property
    def label(self):
        return self.bl_label if self.text is None else self.text


@dataclass
class Label(Item):
    text: str = ""
    icon: str = "NONE"


@dataclass
class Separator(Item):
    factor: float = 1.0
    type: str = "AUTO"


class OperatorProperties:
    """What ``layout.operator()`` returns: assignments are checked against the operator's RNA
    properties (unknown names raise AttributeError, unknown enum values TypeError, as in
    Blender) and recorded in :attr:`values`."""

    def __init__(self, rna):
        object.__setattr__(self, "_rna", rna)
        object.__setattr__(self, "values", {})

    def __setattr__(self, name, value):
        prop = self._rna.properties.get(name)
        if prop is None or name == "rna_type":
            raise AttributeError(f'bpy_struct: attribute "{name}" from "{self._rna.identifier}" '
                                 "is read-only")
        if prop.type == "ENUM" and not prop.is_enum_flag and prop.enum_items \
                and value not in prop.enum_items.keys():
            raise TypeError(f'bpy_struct: item.attr = val: enum "{value}" not found in '
                            f"{tuple(prop.enum_items.keys())}")
        self.values[name] = value

    def __getattr__(self, name):
        if name in self.values:
            return self.values[name]
        prop = self._rna.properties.get(name)
        if prop is None:
            raise AttributeError(name)
        return getattr(prop, "default_flag" if getattr(prop, "is_enum_flag", False) else "default")


def _operator_rna(idname):
    """The operator's RNA struct, or None when no such operator is registered."""
    module, _, name = idname.partition(".")
    if not module or not name:
        return None
    try:
        return getattr(getattr(bpy.ops, module), name).get_rna_type()
    except (AttributeError, KeyError):
        return None


class Layout:
    """A recorded ``UILayout``: ``kind`` is 'root', 'row', 'column', 'box', 'split',
    'column_flow' or 'grid_flow'; ``items`` the layouts and items in order."""

    def __init__(self, kind="root", parent=None, align=False, heading="", context=None,
                 options=None):
        object.__setattr__(self, "attrs", dict(_LAYOUT_DEFAULTS))
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "parent", parent)
        object.__setattr__(self, "align", bool(align))
        object.__setattr__(self, "heading", heading)
        object.__setattr__(self, "heading_used", False)
        object.__setattr__(self, "options", dict(options or {}))
        object.__setattr__(self, "items", [])
        object.__setattr__(self, "context", context if context is not None
                           else (parent.context if parent is not None else None))
        if parent is not None:
            for key in _INHERITED:
                self.attrs[key] = parent.attrs[key]

    @property
    def is_active(self):
        """False when this layout or one above it is inactive (its items are drawn greyed)."""
        return all(node.attrs["active"] for node in _layouts_up(self))

    @property
    def is_enabled(self):
        return all(node.attrs["enabled"] for node in _layouts_up(self))

    @property
    def total_scale_y(self):
        return math.prod(node.attrs["scale_y"] for node in _layouts_up(self))

    def __getattr__(self, name):
        attrs = object.__getattribute__(self, "attrs")
        if name in attrs:
            return attrs[name]
        if name in bpy.types.UILayout.bl_rna.functions:
            raise NotImplementedError(f"layout_recorder: UILayout.{name}() is not recorded yet; "
                                      "add it to tests/layout_recorder.py")
        raise AttributeError(f"'UILayout' object has no attribute '{name}'")

    def __setattr__(self, name, value):
        self._set(name, value)

    def _set(self, name, value):
        if name not in self.attrs or name not in bpy.types.UILayout.bl_rna.properties:
            raise AttributeError(f"bpy_struct: attribute \"{name}\" from \"UILayout\" is read-only"
                                 if name in bpy.types.UILayout.bl_rna.properties
                                 else f"'UILayout' object has no attribute '{name}'")
        self.attrs[name] = value

    # -- sub-layouts ---------------------------------------------------------------------------
    def _sub(self, kind, align=False, heading="", **options):
        sub = Layout(kind, self, align=align, heading=heading, options=options)
        self.items.append(sub)
        return sub

    def row(self, *args, **kwargs):
        a = _bind("row", args, kwargs)
        return self._sub("row", a.get("align", False), a.get("heading", ""))

    def column(self, *args, **kwargs):
        a = _bind("column", args, kwargs)
        return self._sub("column", a.get("align", False), a.get("heading", ""))

    def box(self, *args, **kwargs):
        _bind("box", args, kwargs)
        return self._sub("box")

    def split(self, *args, **kwargs):
        a = _bind("split", args, kwargs)
        return self._sub("split", a.get("align", False), factor=a.get("factor", 0.0))

    def column_flow(self, *args, **kwargs):
        a = _bind("column_flow", args, kwargs)
        return self._sub("column_flow", a.get("align", False), columns=a.get("columns", 0))

    def grid_flow(self, *args, **kwargs):
        a = _bind("grid_flow", args, kwargs)
        align = a.pop("align", False)
        return self._sub("grid_flow", align, **a)

    # -- items ---------------------------------------------------------------------------------
    def _flags(self):
        return dict(use_property_split=self.attrs["use_property_split"],
                    use_property_decorate=self.attrs["use_property_decorate"],
                    alert=self.attrs["alert"])

    def _take_heading(self, prop, text, icon, icon_only):
        """The heading of this layout or the nearest layout above that has an unused one, when
        this property shows it (then it is used up), else "". As uiLayout::prop does: under
        use_property_split only a checkbox without icon (its label sits right of the box) or a
        property with empty text leaves the label column free for the heading; every other
        property fills it with its own name and the heading waits for a later item. Without
        the split the heading becomes a label of the heading's layout."""
        node = self
        while node is not None and not (node.heading and not node.heading_used):
            node = node.parent
        if node is None:
            return ""
        if self.attrs["use_property_split"]:
            checkbox = (prop.type == "BOOLEAN" and not getattr(prop, "is_array", False)
                        and icon == "NONE" and not icon_only)
            if not checkbox and (prop.name if text is None else text) != "":
                return ""
        object.__setattr__(node, "heading_used", True)
        return node.heading

    def unused_headings(self):
        """Layouts below (and at) this one whose heading no item shows: in Blender such a
        heading is never drawn."""
        return [node for node in [self, *self.walk(Layout)] if node.heading and not node.heading_used]

    def prop(self, *args, **kwargs):
        a = _bind("prop", args, kwargs)
        data, name = a.pop("data"), a.pop("property")
        text, icon = a.pop("text", None), a.pop("icon", "NONE")
        item = Prop(self, **self._flags(), data=data, name=name, text=text, icon=icon, options=a)
        rna = getattr(data, "bl_rna", None)
        prop = rna.properties.get(name) if rna is not None else None
        if prop is not None and name != "rna_type":
            scene = getattr(self.context, "scene", None) if self.context is not None else None
            item.found = True
            item.ui_name, item.description = prop.name, prop.description
            item.type, item.subtype = prop.type, prop.subtype
            item.unit = getattr(prop, "unit", "NONE")
            item.value = getattr(data, name)
            item.display = display_value(data, prop, scene)
            if prop.type == "ENUM":
                item.enum_items = tuple((e.identifier, e.name, e.description)
                                        for e in prop.enum_items)
            item.heading = self._take_heading(prop, text, icon, a.get("icon_only", False))
        self.items.append(item)

    def operator(self, *args, **kwargs):
        a = _bind("operator", args, kwargs)
        idname = a.pop("operator")
        text, icon = a.pop("text", None), a.pop("icon", "NONE")
        rna = _operator_rna(idname)
        item = Operator(self, **self._flags(), idname=idname, registered=rna is not None,
                        text=text, icon=icon, options=a)
        self.items.append(item)
        if rna is None:
            return None          # Blender: a greyed "unknown operator" button, returns None
        item.bl_label, item.description = rna.name, rna.description
        item.properties = OperatorProperties(rna)
        return item.properties

    def label(self, *args, **kwargs):
        a = _bind("label", args, kwargs)
        self.items.append(Label(self, **self._flags(), text=a.get("text", ""),
                                icon=a.get("icon", "NONE")))

    def separator(self, *args, **kwargs):
        a = _bind("separator", args, kwargs)
        self.items.append(Separator(self, **self._flags(), factor=a.get("factor", 1.0),
                                    type=a.get("type", "AUTO")))

    # -- reading the record --------------------------------------------------------------------
    def walk(self, kind=None):
        """Every item and layout below this one, depth first in drawing order (only those of
        class ``kind`` if given)."""
        for item in self.items:
            if kind is None or isinstance(item, kind):
                yield item
            if isinstance(item, Layout):
                yield from item.walk(kind)

    def dump(self, indent=0):
        """The tree as indented text (for failure messages and debugging)."""
        pad = "  " * indent
        flags = [k for k in ("align",) if self.align]
        flags += [f"{k}={self.attrs[k]!r}" for k in ("active", "enabled", "use_property_split",
                                                       "scale_y")
                  if self.attrs[k] != _LAYOUT_DEFAULTS[k]]
        if self.heading:
            flags.append(f"heading={self.heading!r}")
        lines = [f"{pad}{self.kind}" + (f" ({', '.join(flags)})" if flags else "")]
        for item in self.items:
            if isinstance(item, Layout):
                lines.append(item.dump(indent + 1))
            elif isinstance(item, Prop):
                shown = "checkbox" if item.display is None else repr(item.display)
                lines.append(f"{pad}  prop {item.name}: {item.label!r} = {shown}"
                             + ("" if item.found else "  (NOT FOUND)"))
            elif isinstance(item, Operator):
                extra = f" {item.properties.values}" if item.properties and item.properties.values else ""
                lines.append(f"{pad}  operator {item.idname}: {item.label!r} icon={item.icon}{extra}"
                             + ("" if item.registered else "  (UNKNOWN)"))
            elif isinstance(item, Label):
                lines.append(f"{pad}  label {item.text!r} icon={item.icon}")
            else:
                lines.append(f"{pad}  separator")
        return "\n".join(lines)


class _PanelSelf:
    """``self`` for a panel's draw: the recording layout, the class's attributes otherwise."""

    def __init__(self, panel_cls, layout):
        self.layout = layout
        self._cls = panel_cls

    def __getattr__(self, name):
        return getattr(self._cls, name)


def record(draw, context=None):
    """Run ``draw(layout, context)`` on a fresh recording layout; returns the root."""
    context = context if context is not None else bpy.context
    root = Layout("root", context=context)
    root.attrs["use_property_decorate"] = True    # a panel's layout decorates by default
    draw(root, context)
    return root


def record_panel(panel_cls, context=None):
    """Run a registered panel class's ``draw(self, context)``; returns the root layout, or
    None when the panel's ``poll`` says it is hidden."""
    context = context if context is not None else bpy.context
    poll = getattr(panel_cls, "poll", None)
    if poll is not None and not poll(context):
        return None
    return record(lambda layout, ctx: panel_cls.draw(_PanelSelf(panel_cls, layout), ctx), context)
