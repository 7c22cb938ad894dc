// Live machine view: the machine from above in machine millimetres (SVG), drawn once per tray spec from
// /api/layout; then the head follows the PLC's X/Y/Z and the work tray's cells take the PLC's per-cell results.
import { get } from "./api.js";
import { $, fmt, figures, svg } from "./ui.js";

let layout = null;
let layoutSpec = null;
let loading = false;
const parts = { workCells: [], supplyCells: [], head: null, bridge: null, workGroup: null, emptyStation: null };

async function ensureLayout(spec) {
  if ((layout && layoutSpec === spec) || loading) return;
  loading = true;
  try {
    layout = await get("/api/layout", spec ? { spec } : null);
    layoutSpec = spec;
    draw();
  } catch (err) {
    console.error("layout", err);
  } finally {
    loading = false;
  }
}

const points = (pts) => pts.map(([x, y]) => `${x},${y}`).join(" ");
const corners = (centre, size) => [[centre[0] - size[0] / 2, centre[1] - size[1] / 2], [centre[0] + size[0] / 2, centre[1] + size[1] / 2]];

function draw() {
  const root = $("#machine-svg");
  const all = [...layout.work.outline_mm, ...layout.supply.outline_mm];
  const d = layout.discard;
  const [[dx0, dy0]] = corners(d.centre_mm, d.size_mm);
  all.push(...corners(d.centre_mm, d.size_mm));
  all.push([0, 0], [layout.strokes_mm.x, layout.strokes_mm.y]);
  const xs = all.map((p) => p[0]), ys = all.map((p) => p[1]);
  const margin = 40, labelRoom = 70; // room above the trays for their names
  const [x0, y0] = [Math.min(...xs) - margin, Math.min(...ys) - margin - labelRoom];
  const [w, h] = [Math.max(...xs) - x0 + margin, Math.max(...ys) - y0 + margin];
  root.setAttribute("viewBox", `${x0} ${y0} ${w} ${h}`);
  const workXs = layout.work.outline_mm.map((p) => p[0]);
  const belt = svg("rect", { class: "belt", x: Math.min(...workXs) - 10, y: y0, width: Math.max(...workXs) - Math.min(...workXs) + 20, height: h });
  const strokeArea = svg("rect", { class: "stroke-area", x: 0, y: 0, width: layout.strokes_mm.x, height: layout.strokes_mm.y });
  const discard = svg("rect", { class: "discard", x: dx0, y: dy0, width: d.size_mm[0], height: d.size_mm[1] });
  const tray = (t, name) => {
    const group = svg("g", { "data-tray": name });
    group.append(svg("polygon", { class: "tray-outline", points: points(t.outline_mm) }));
    const cells = t.cells_mm.map((c, i) => svg("polygon", { class: "cell c-keep", points: points(c), "data-index": i }));
    group.append(...cells);
    return { group, cells };
  };
  const work = tray(layout.work, "work");
  const supply = tray(layout.supply, "supply");
  // a name above an outline, centred on it
  const label = (text, outline) => {
    const xs = outline.map((p) => p[0]);
    return svg("text", { class: "station-label", x: (Math.min(...xs) + Math.max(...xs)) / 2, y: Math.min(...outline.map((p) => p[1])) - 16, "text-anchor": "middle", text });
  };
  const emptyStation = svg("polygon", { class: "discard", points: points(layout.work.outline_mm) });
  parts.bridge = svg("rect", { class: "bridge", x: -20, y: 0, width: 40, height: layout.strokes_mm.y });
  parts.head = svg("circle", { class: "head", cx: 0, cy: 0, r: 30, id: "machine-head" }, svg("title", { text: "the head (jaw)" }));
  root.replaceChildren(strokeArea, belt, discard, emptyStation, work.group, supply.group,
    label("work station", layout.work.outline_mm), label("supply", layout.supply.outline_mm),
    discardLabel(d), parts.bridge, parts.head);
  Object.assign(parts, { workCells: work.cells, supplyCells: supply.cells, workGroup: work.group, emptyStation });
}

// the discard box is narrow: its name runs along it, inside, when it is taller than wide
function discardLabel(d) {
  const [cx, cy] = d.centre_mm;
  const along = d.size_mm[1] > d.size_mm[0];
  return svg("text", { class: "station-label", x: cx, y: cy, "text-anchor": "middle", "dominant-baseline": "central",
    transform: along ? `rotate(-90 ${cx} ${cy})` : null, text: "discard" });
}

function cellClass(index, tray, cells) {
  if (cells) {
    if (cells.cull_failed.includes(index)) return "c-cull-failed";
    if (cells.replant_failed.includes(index)) return "c-replant-failed";
    if (cells.done.includes(index)) return "c-ok";
  }
  return tray && tray.cull.includes(index) ? "c-job" : "c-keep";
}

export function render(snapshot) {
  const tray = snapshot.tray;
  const spec = tray ? tray.spec : ((snapshot.parameters || {}).desired || {})["tray.spec"];
  ensureLayout(spec ? String(spec) : null);
  const m = snapshot.machine;
  if (!layout || !parts.head) return;
  parts.workGroup.setAttribute("visibility", tray ? "visible" : "hidden");
  parts.emptyStation.setAttribute("visibility", tray ? "hidden" : "visible");
  if (m) {
    parts.head.setAttribute("cx", m.x_mm);
    parts.head.setAttribute("cy", m.y_mm);
    parts.head.dataset.x = m.x_mm;
    parts.head.dataset.y = m.y_mm;
    parts.head.setAttribute("r", 20 + 20 * (1 - Math.min(1, m.z_mm / layout.strokes_mm.z))); // smaller when lower
    parts.bridge.setAttribute("x", m.x_mm - 20);
    const cells = m.cells && tray ? m.cells : null;
    parts.workCells.forEach((node, i) => node.setAttribute("class", "cell " + cellClass(i, tray, cells)));
    const total = parts.supplyCells.length;
    const taken = Math.max(0, total - (m.supply_remaining ?? total));
    parts.supplyCells.forEach((node, i) => node.setAttribute("class", "cell " + (i < taken ? "c-taken" : "c-supply")));
    $("#z-bar").style.height = `${Math.min(100, (100 * m.z_mm) / layout.strokes_mm.z)}%`;
  }
  const inputs = (m && m.inputs) || {};
  const yes = (v) => (v === undefined ? "–" : v ? "yes" : "no");
  figures($("#machine-figures"), [
    ["X", fmt(m?.x_mm, 1, "mm"), "x"], ["Y", fmt(m?.y_mm, 1, "mm"), "y"], ["Z (down)", fmt(m?.z_mm, 1, "mm"), "z"],
    ["Jaw holds a plug", yes(inputs.jaw_gripping)], ["Tray at camera (sensor 1)", yes(inputs.sensor1)],
    ["Tray at work station (sensor 2)", yes(inputs.sensor2)], ["Belt moving", yes(inputs.belt_moving)],
    ["Supply tray in place", yes(inputs.supply_present)], ["E-stop pressed", yes(inputs.estop_input)],
  ]);
}
