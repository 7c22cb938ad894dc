// A small line chart in SVG (no chart library): x = tray number, one polyline per series, gaps for missing values.
import { svg } from "./ui.js";

const W = 800, H = 260, L = 56, R = 16, T = 28, B = 36;

function ticks(min, max, count = 5) {
  const span = max - min || 1;
  const step = 10 ** Math.floor(Math.log10(span / count));
  const nice = [1, 2, 5, 10].map((k) => k * step).find((s) => span / s <= count) || step * 10;
  const out = [];
  for (let v = Math.ceil(min / nice) * nice; v <= max + 1e-9; v += nice) out.push(Number(v.toFixed(10)));
  return out;
}

export function lineChart(root, { x, series, unit = "", yMin = null, yMax = null, empty = "no trays in this period" }) {
  root.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const values = series.flatMap((s) => s.values.filter((v) => v !== null && v !== undefined));
  if (!x.length || !values.length) {
    root.replaceChildren(svg("text", { x: W / 2, y: H / 2, "text-anchor": "middle", text: empty }));
    return;
  }
  let lo = yMin ?? Math.min(...values), hi = yMax ?? Math.max(...values);
  if (lo === hi) { lo -= 1; hi += 1; }
  const sx = (i) => L + (x.length === 1 ? (W - L - R) / 2 : (i * (W - L - R)) / (x.length - 1));
  const sy = (v) => T + (1 - (v - lo) / (hi - lo)) * (H - T - B);
  const parts = [];
  for (const v of ticks(lo, hi)) {
    parts.push(svg("line", { class: "grid", x1: L, x2: W - R, y1: sy(v), y2: sy(v) }));
    parts.push(svg("text", { x: L - 6, y: sy(v) + 4, "text-anchor": "end", text: `${v}${unit}` }));
  }
  parts.push(svg("line", { class: "axis", x1: L, x2: L, y1: T, y2: H - B }), svg("line", { class: "axis", x1: L, x2: W - R, y1: H - B, y2: H - B }));
  const every = Math.max(1, Math.ceil(x.length / 12));
  x.forEach((label, i) => { if (i % every === 0) parts.push(svg("text", { x: sx(i), y: H - B + 18, "text-anchor": "middle", text: `#${label}` })); });
  series.forEach((s, k) => {
    let run = [];
    const flush = () => { if (run.length) parts.push(svg("polyline", { class: "series", stroke: s.colour, points: run.join(" ") })); run = []; };
    s.values.forEach((v, i) => {
      if (v === null || v === undefined) { flush(); return; }
      run.push(`${sx(i)},${sy(v)}`);
      parts.push(svg("circle", { cx: sx(i), cy: sy(v), r: 3.5, fill: s.colour }, svg("title", { text: `${s.name} tray #${x[i]}: ${v.toFixed(2)}${unit}` })));
    });
    flush();
    const at = L + 10 + series.slice(0, k).reduce((sum, other) => sum + 40 + 8 * other.name.length, 0); // after the names before
    parts.push(svg("rect", { x: at, y: 6, width: 14, height: 14, fill: s.colour }));
    parts.push(svg("text", { x: at + 20, y: 18, text: s.name }));
  });
  root.replaceChildren(...parts);
}
