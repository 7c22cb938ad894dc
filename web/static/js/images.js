// Image processing: the latest tray picture (rectified) with every cell's box coloured by class, details on
// hover or touch, the leaf-area bubble chart, and the two tests: classify an uploaded photo, take a camera picture.
import { get, post, upload } from "./api.js";
import { $, el, fmt, reportTo, say, svg } from "./ui.js";

const COLOURS = { healthy: "#2e9e4f", weak: "#e0a100", empty: "#c0392b" };
let shown = null; // the analysis on screen
let showingTest = false;
let latestId = null;
let selected = null;

function details(cell) {
  const box = $("#cell-details");
  if (!cell) { box.replaceChildren(el("p", { class: "hint", text: "Touch a cell to see its class, probabilities and leaf area." })); return; }
  const probs = Object.entries(cell.probabilities || {}).map(([k, v]) => el("li", { text: `${k}: ${(100 * v).toFixed(1)} %` }));
  box.replaceChildren(
    el("h3", { text: `Cell row ${cell.row}, column ${cell.col}` }),
    el("p", {}, el("b", { text: cell.class }), ` (confidence ${(100 * cell.confidence).toFixed(0)} %)`, cell.unsure ? el("b", { text: " · unsure" }) : null),
    el("ul", {}, probs),
    el("p", { text: `Leaf area ${fmt(cell.leaf_area_mm2, 1, "mm²")}` }),
    el("p", { text: `Decision: ${cell.action}${cell.reason ? ` (${cell.reason})` : ""}` }),
  );
}

function draw(analysis, title) {
  shown = analysis;
  const root = $("#tray-image");
  $("#image-title").textContent = title;
  if (!analysis) {
    root.replaceChildren(svg("text", { x: 20, y: 40, fill: "#fff", text: "No tray pictured yet." }));
    root.setAttribute("viewBox", "0 0 600 120");
    $("#image-summary").textContent = "";
    $("#bubble-chart").replaceChildren();
    details(null);
    return;
  }
  const [w, h] = analysis.image_px;
  root.setAttribute("viewBox", `0 0 ${w} ${h}`);
  const picture = svg("image", { href: `/api/images/${analysis.image_id}`, x: 0, y: 0, width: w, height: h });
  const boxes = analysis.cells.map((cell) => {
    const [x0, y0, x1, y1] = cell.box_px;
    const rect = svg("rect", {
      class: "cell-box" + (cell.flagged ? " flagged" : ""), x: x0, y: y0, width: x1 - x0, height: y1 - y0,
      stroke: COLOURS[cell.class] || "#fff", "data-index": cell.index, "data-class": cell.class, tabindex: 0,
    });
    rect.append(svg("title", { text: `(${cell.row},${cell.col}) ${cell.class} ${(100 * cell.confidence).toFixed(0)} %` }));
    const pick = () => { selected?.classList.remove("selected"); selected = rect; rect.classList.add("selected"); details(cell); };
    rect.addEventListener("click", pick);
    rect.addEventListener("mouseenter", pick);
    rect.addEventListener("keydown", (e) => { if (e.key === "Enter") pick(); });
    return rect;
  });
  root.replaceChildren(picture, ...boxes);
  const c = analysis.counts;
  const tray = `${analysis.tray_id ? `Tray #${analysis.tray_id}` : "Tray"} (${analysis.tray.rows * analysis.tray.cols} cells)`;
  $("#image-summary").textContent = `${tray}: ${c.healthy} healthy, ${c.weak} weak, ${c.empty} empty; ` +
    `${analysis.cull.length} to replace, ${analysis.flagged.length} unsure · ${analysis.method} method` +
    (analysis.t_s ? ` · ${new Date(analysis.t_s * 1000).toLocaleTimeString()}` : "");
  bubbles(analysis);
  details(null);
}

function bubbles(analysis) {
  const { rows, cols } = analysis.tray;
  const pitch = 40;
  const chart = $("#bubble-chart");
  chart.setAttribute("viewBox", `0 0 ${cols * pitch} ${rows * pitch}`);
  const largest = Math.max(1, ...analysis.cells.map((c) => c.leaf_area_mm2 || 0));
  chart.replaceChildren(...analysis.cells.map((cell) => {
    const r = (pitch / 2 - 2) * Math.sqrt((cell.leaf_area_mm2 || 0) / largest);
    const cx = (cell.col - 0.5) * pitch, cy = (cell.row - 0.5) * pitch;
    return svg("g", {},
      svg("rect", { x: cx - pitch / 2 + 1, y: cy - pitch / 2 + 1, width: pitch - 2, height: pitch - 2, fill: "#f4f1ec", stroke: "#ddd" }),
      svg("circle", { cx, cy, r: Math.max(r, 1), fill: COLOURS[cell.class] || "#999", "fill-opacity": 0.85 },
        svg("title", { text: `(${cell.row},${cell.col}) ${fmt(cell.leaf_area_mm2, 1, "mm²")}` })));
  }));
}

async function showLatest() {
  showingTest = false;
  const { analysis } = await get("/api/analysis/latest");
  latestId = analysis ? analysis.image_id : null;
  draw(analysis, analysis ? `Latest picture${analysis.tray_id ? `: tray #${analysis.tray_id}` : ""}` : "Latest picture");
}

async function runTest(promise, title) {
  const message = $("#image-message");
  say(message, "Classifying…", "busy");
  try {
    const answer = await promise;
    showingTest = true;
    draw(answer.analysis, title);
    say(message, `${title}: done in ${fmt(answer.analysis.timing_ms.total ?? null, 0, "ms")}.`, "ok");
  } catch (err) {
    say(message, `${title} failed: ${err.message}`, "error");
  }
}

export function init() {
  $("#classify-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const file = $("#classify-file").files[0];
    if (!file) { say($("#image-message"), "Choose a photo first.", "error"); return; }
    const form = new FormData();
    form.append("image", file);
    form.append("tray_spec", $("#classify-spec").value.trim());
    runTest(upload("/api/classify", form), `Algorithm test: ${file.name}`);
  });
  $("#picture-test").addEventListener("click", () => runTest(post("/api/picture_test", {}), "Picture test"));
  $("#show-latest").addEventListener("click", () => showLatest().catch(reportTo("#image-message")));
  showLatest().catch(reportTo("#image-message"));
}

export function render(snapshot) {
  const brief = snapshot.latest_analysis;
  const id = brief ? brief.image_id : null;
  if (!showingTest && id && id !== latestId) showLatest().catch(() => {});
}
