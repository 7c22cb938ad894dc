// Image processing: a tray picture (rectified) with every cell's box coloured by class, details on hover or touch,
// the leaf-area bubble chart, and the two tests: classify an uploaded photo, take a camera picture.
// A person's part: why a tray needs review, the operator setting a cell's class (a correction, recorded with the
// picture and used for the tray's job while it waits), and the decision on a tray held for review.
import { get, post, role, upload } from "./api.js";
import * as models from "./models.js";
import { $, el, fmt, reportTo, say, svg } from "./ui.js";

const COLOURS = { healthy: "#2e9e4f", weak: "#e0a100", empty: "#c0392b" };
const CLASSES = ["empty", "weak", "healthy"];
let shown = null; // the analysis on screen
let showingTest = false;
let showingTray = null; // a tray chosen from the review list: the latest picture does not replace it
let latestId = null;
let selectedIndex = null;
let snapshotNow = null;

function details(cell) {
  const box = $("#cell-details");
  if (!cell) { box.replaceChildren(el("p", { class: "hint", text: "Touch a cell to see its class, probabilities and leaf area." })); return; }
  const probs = Object.entries(cell.probabilities || {}).map(([k, v]) => el("li", { text: `${k}: ${(100 * v).toFixed(1)} %` }));
  const corrected = cell.corrected
    ? el("p", { "data-corrected": cell.index }, el("b", { text: `Corrected to ${cell.class}` }),
      ` by ${cell.corrected.by} (the classifier said ${cell.classified_as})`)
    : null;
  box.replaceChildren(...[
    el("h3", { text: `Cell row ${cell.row}, column ${cell.col}` }),
    el("p", {}, el("b", { text: cell.class }), ` (confidence ${(100 * cell.confidence).toFixed(0)} %)`, cell.unsure ? el("b", { text: " · unsure" }) : null),
    corrected,
    cell.doubt ? el("p", { class: "doubt", text: `Doubt: ${cell.doubt}` }) : null,
    el("ul", {}, probs),
    el("p", { text: `Leaf area ${fmt(cell.leaf_area_mm2, 1, "mm²")}` }),
    el("p", { text: `${cell.corrected ? "Decision at the capture" : "Decision"}: ${cell.action}${cell.reason ? ` (${cell.reason})` : ""}` }),
    correction(cell),
  ].filter(Boolean));
}

// the operator's "this cell is really ...": only on a tray's capture as recorded (a test or verification picture
// has no recorded view to correct)
function correction(cell) {
  if (!shown || !shown.tray_id || !Array.isArray(shown.corrections)) return null;
  const trayId = shown.tray_id;
  const operator = role() === "operator";
  return el("div", { class: "set-class", role: "group", "aria-label": "set the cell's class" },
    CLASSES.map((name) => el("button", {
      type: "button", class: "small", "data-set-class": name, "data-operator": true, disabled: !operator,
      title: operator ? `record that this cell is ${name}` : "read-only login", text: `It is ${name}`,
      onclick: () => correct(trayId, cell, name),
    })));
}

async function correct(trayId, cell, name) {
  const message = $("#image-message");
  try {
    const answer = await post("/api/corrections", { tray_id: trayId, index: cell.index, class: name });
    say(message, `Cell (${cell.row}, ${cell.col}) of tray #${trayId} set to ${name}: ${answer.used}.`, "ok");
    selectedIndex = cell.index;
    await showTray(trayId, true);
  } catch (err) {
    say(message, `Not recorded: ${err.message}`, "error");
  }
}

function draw(analysis, title) {
  if (!(shown && analysis && shown.tray_id && shown.tray_id === analysis.tray_id)) selectedIndex = null;
  shown = analysis;
  const root = $("#tray-image");
  $("#image-title").textContent = title;
  if (!analysis) {
    root.replaceChildren(svg("text", { x: 20, y: 40, fill: "#fff", text: "No tray pictured yet." }));
    root.setAttribute("viewBox", "0 0 600 120");
    root.dataset.view = "none";
    $("#image-summary").textContent = "";
    $("#bubble-chart").replaceChildren();
    details(null);
    reviewBox();
    return;
  }
  const [w, h] = analysis.image_px;
  root.setAttribute("viewBox", `0 0 ${w} ${h}`);
  root.dataset.view = Array.isArray(analysis.corrections) ? "tray" : "picture";
  root.dataset.tray = analysis.tray_id || "";
  const picture = svg("image", { href: `/api/images/${analysis.image_id}`, x: 0, y: 0, width: w, height: h });
  let chosen = null;
  const boxes = analysis.cells.map((cell) => {
    const [x0, y0, x1, y1] = cell.box_px;
    const rect = svg("rect", {
      class: "cell-box" + (cell.flagged || cell.doubt ? " flagged" : "") + (cell.corrected ? " corrected" : ""),
      x: x0, y: y0, width: x1 - x0, height: y1 - y0,
      stroke: COLOURS[cell.class] || "#fff", "data-index": cell.index, "data-class": cell.class, tabindex: 0,
    });
    rect.append(svg("title", { text: `(${cell.row},${cell.col}) ${cell.class} ${(100 * cell.confidence).toFixed(0)} %` }));
    const pick = () => {
      $("#tray-image .cell-box.selected")?.classList.remove("selected");
      rect.classList.add("selected");
      selectedIndex = cell.index;
      details(cell);
    };
    // a touched cell keeps its tray on screen (a new picture must not slide under the operator's finger)
    rect.addEventListener("click", () => {
      if (analysis.tray_id && Array.isArray(analysis.corrections)) {
        showingTray = analysis.tray_id;
        $("#image-title").textContent = `Tray #${analysis.tray_id}`;
      }
      pick();
    });
    rect.addEventListener("mouseenter", pick);
    rect.addEventListener("keydown", (e) => { if (e.key === "Enter") pick(); });
    if (cell.index === selectedIndex) chosen = pick;
    return rect;
  });
  root.replaceChildren(picture, ...boxes);
  const c = countsOf(analysis);
  const tray = `${analysis.tray_id ? `Tray #${analysis.tray_id}` : "Tray"} (${analysis.tray.rows * analysis.tray.cols} cells)`;
  const fixed = (analysis.corrections || []).length;
  $("#image-summary").textContent = `${tray}: ${c.healthy} healthy, ${c.weak} weak, ${c.empty} empty; ` +
    `${analysis.cull.length} to replace, ${analysis.flagged.length} unsure · ${analysis.method} method` +
    (analysis.model ? ` (${analysis.model})` : "") + (fixed ? ` · ${fixed} correction${fixed > 1 ? "s" : ""}` : "") +
    (analysis.t_s ? ` · ${new Date(analysis.t_s * 1000).toLocaleTimeString()}` : "");
  bubbles(analysis);
  if (chosen) chosen(); else details(null);
  reviewBox();
}

function countsOf(analysis) {
  const counts = { empty: 0, weak: 0, healthy: 0 };
  for (const cell of analysis.cells) if (cell.class in counts) counts[cell.class] += 1;
  return counts;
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

// --- review: why, the waiting trays, the decision on a held tray ---------------------------------------------
function reviewBox() {
  const waiting = (snapshotNow && snapshotNow.review && snapshotNow.review.waiting) || [];
  const review = shown && shown.review && shown.review.needed ? shown.review : null;
  const grid = shown && shown.grid && shown.grid.mode === "nominal" ? shown.grid : null;
  $("#review-card").hidden = !waiting.length && !review && !grid;
  const inHand = snapshotNow && snapshotNow.tray;
  const where = (id) => (inHand && inHand.tray_id === id && inHand.phase === "held" ? " (held at the work station)" : "");
  $("#review-waiting").replaceChildren(...waiting.map((w) => el("li", {},
    el("button", { type: "button", class: "small", "data-review-tray": w.tray_id, text: `Tray #${w.tray_id}${where(w.tray_id)}: ${w.reason}`,
      onclick: () => showTray(w.tray_id, true).catch(reportTo("#review-message")) }))));
  const why = [];
  if (review) {
    why.push(el("p", { "data-review-reason": "" }, el("b", { text: "Why: " }), review.reason));
    const figures = Object.entries(review).filter(([k]) => k !== "needed" && k !== "reason");
    if (figures.length) why.push(el("ul", {}, figures.map(([k, v]) => el("li", { text: `${k}: ${typeof v === "number" ? fmt(v, 3) : v}` }))));
    const doubtful = shown.cells.filter((c) => c.doubt).length;
    if (doubtful) why.push(el("p", { class: "doubt", text: `${doubtful} cells where the measured leaf disagrees with the class (dashed).` }));
  }
  if (grid) why.push(el("p", { text: `The grid was taken on trust (nominal): ${grid.reason}` }));
  $("#review-why").replaceChildren(...why);
  const held = Boolean(shown && inHand && inHand.phase === "held" && inHand.tray_id === shown.tray_id);
  const waitingHere = Boolean(shown && waiting.some((w) => w.tray_id === shown.tray_id));
  $("#review-actions").hidden = !(held || waitingHere);
  const operator = role() === "operator";
  for (const id of ["#review-cull", "#review-pass"]) $(id).disabled = !operator;
}

async function decide(decision) {
  const message = $("#review-message");
  try {
    await post("/api/reviews/decide", { tray_id: shown.tray_id, decision });
    say(message, decision === "cull" ? `Tray #${shown.tray_id}: culled as corrected.` : `Tray #${shown.tray_id}: let pass uncut.`, "ok");
  } catch (err) {
    say(message, `Not done: ${err.message}`, "error");
  }
}

async function showTray(trayId, pinned) {
  const { analysis } = await get(`/api/trays/${trayId}/view`);
  showingTest = false;
  showingTray = pinned ? trayId : null;
  draw(analysis, pinned ? `Tray #${trayId}` : `Latest picture: tray #${trayId}`);
}

async function showLatest() {
  showingTest = false;
  showingTray = null;
  const { analysis } = await get("/api/analysis/latest");
  latestId = analysis ? analysis.image_id : null;
  if (analysis && analysis.tray_id && analysis.round === 0) { await showTray(analysis.tray_id, false); return; }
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
  $("#review-cull").addEventListener("click", () => decide("cull"));
  $("#review-pass").addEventListener("click", () => decide("pass"));
  models.init();
  showLatest().catch(reportTo("#image-message"));
}

export function render(snapshot) {
  snapshotNow = snapshot;
  const brief = snapshot.latest_analysis;
  const id = brief ? brief.image_id : null;
  if (!showingTest && showingTray === null && id && id !== latestId) showLatest().catch(() => {});
  reviewBox();
  models.render(snapshot);
}
