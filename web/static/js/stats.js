// Statistics: per tray and over a period (the paper's Q1, Q2, Q, H, M, cycle time, throughput), history plots,
// survival entry three days after replanting, the plug weighing behind H, CSV export of the same period.
// One word for each figure, the same as the CSV's columns and docs/dashboard.md: "failed cells (S)" are the cells the
// first picture found unqualified (CSV failed_cells); what the work did not put right is S1 + S2, never "failed".
import { get, post, role } from "./api.js";
import { lineChart } from "./chart.js";
import { $, $$, el, fmt, headRow, reportTo, say } from "./ui.js";

let lastTrays = null;
let refreshTimer = null;

function period() {
  const choice = $("#period").value;
  const now = Date.now() / 1000;
  if (choice === "today") { const d = new Date(); d.setHours(0, 0, 0, 0); return { start_t_s: d.getTime() / 1000 }; }
  if (choice === "7d") return { start_t_s: now - 7 * 86400 };
  if (choice === "30d") return { start_t_s: now - 30 * 86400 };
  return {};
}

const pct = (v) => fmt(v, 1, "%");
const count = (v) => fmt(v, 0);
const finished = (trays) => trays.filter((t) => t.status === "done").length;
// the period's totals in four groups an operator reads top-down; [key for tests, label, value]
const TOTALS = [
  ["Trays", [
    ["trays", "Trays pictured", (t) => count(t.trays)], ["trays_done", "Trays finished", (t, trays) => count(finished(trays))],
    ["throughput_trays_h", "Throughput", (t) => fmt(t.throughput_trays_h, 1, "trays/h")],
    ["tray_s", "Time per tray", (t) => fmt(t.tray_s, 1, "s")], ["cycle_s_mean", "Time per replaced cell", (t) => fmt(t.cycle_s_mean, 2, "s")]]],
  ["Cells seen", [
    ["cells", "Cells", (t) => count(t.cells)], ["healthy", "Healthy", (t) => count(t.healthy)], ["weak", "Weak", (t) => count(t.weak)],
    ["empty", "Empty", (t) => count(t.empty)], ["failed_cells", "Failed cells, to replace (S)", (t) => count(t.failed_cells)]]],
  ["Work done", [
    ["culled", "Culled", (t) => count(t.culled)], ["replanted", "Replanted", (t) => count(t.replanted)],
    ["not_culled", "Cull failed (S1)", (t) => count(t.not_culled)], ["replant_failed", "Replant lost (S2)", (t) => count(t.replant_failed)]]],
  ["Quality (mean per tray)", [
    ["Q_pct", "Q: cells put right", (t) => pct(t.Q_pct)], ["Q1_pct", "Q1: culling", (t) => pct(t.Q1_pct)],
    ["Q2_pct", "Q2: replanting", (t) => pct(t.Q2_pct)], ["Q_verified_pct", "Q after checks", (t) => pct(t.Q_verified_pct)],
    ["H_pct", "H: substrate broken", (t) => entered(t.H_pct, t.H_trays, "not weighed", "weighed")],
    ["M_pct", "M: survival after 3 days", (t) => entered(t.M_pct, t.M_trays, "not counted", "counted")]]],
];

// H and M come from what a person enters for a finished tray (the machine cannot weigh plugs nor count seedlings
// days later): say so instead of a bare dash, and over how many trays the mean is
function entered(value, trays, none, done) {
  if (value === null || value === undefined) return `${none} yet`;
  return `${pct(value)} (${count(trays)} ${trays === 1 ? "tray" : "trays"} ${done})`;
}

function totals(t, trays) {
  $("#totals").replaceChildren(...TOTALS.map(([title, rows]) => el("section", { class: "total-group" },
    el("h3", { text: title }),
    el("dl", {}, rows.flatMap(([key, label, value], i) => [
      el("dt", { text: label }), el("dd", { text: value(t, trays), "data-total": key, class: i === 0 ? "first" : "" })])))));
}

// a tray's status in words: open while it is on its way or at the work station, closed when it passed without work
const STATUS = { open: "on its way", done: "done", closed: "passed, not worked", passed: "passed uncut" };
let trayAtStation = null; // from the live snapshot

function when(t_s) {
  const d = new Date(t_s * 1000);
  const today = d.toDateString() === new Date().toDateString();
  return today ? d.toLocaleTimeString(undefined, { timeStyle: "short" }) : d.toLocaleString(undefined, { dateStyle: "short", timeStyle: "short" });
}

function table(trays) {
  const operator = role() === "operator";
  const head = headRow(["Tray", "Status", "Healthy / weak / empty", "Failed cells (S)", "Culled / replanted",
    "Not put right (S1 + S2)", "Q1 %", "Q2 %", "Q %", "Q checked %", "Time s: per cell / tray", "H %",
    "Alive after 3 days", "M %"]);
  const rows = [...trays].reverse().map((t) => {
    const input = el("input", { type: "number", min: 0, max: t.cells, step: 1, value: t.survival_alive ?? "", "aria-label": `alive in tray ${t.tray_id}`, disabled: !operator });
    const save = el("button", { type: "button", class: "small", text: "Save", disabled: !operator, title: operator ? "" : "read-only login" });
    save.addEventListener("click", () => saveSurvival(t.tray_id, input));
    const done = t.status === "done";
    const status = t.status === "open" && t.tray_id === trayAtStation ? "at the station" : STATUS[t.status] || t.status;
    return el("tr", { "data-tray": t.tray_id },
      el("td", {}, `#${t.tray_id}`, el("small", { class: "sub", text: `${t.cells} cells, ${when(t.captured_t_s)}` })),
      el("td", { class: `status-${t.status}`, text: status + (t.close_reason ? `: ${t.close_reason}` : ""), title: t.close_reason || "" }),
      el("td", { class: "num", text: `${count(t.healthy)} / ${count(t.weak)} / ${count(t.empty)}` }),
      el("td", { class: "num", "data-col": "failed_cells", text: done ? count(t.failed_cells) : "–" }),
      el("td", { class: "num", text: done ? `${count(t.culled)} / ${count(t.replanted)}` : "–" }),
      el("td", { class: "num", "data-col": "not_put_right", text: done ? count((t.not_culled ?? 0) + (t.replant_failed ?? 0)) : "–" }),
      ...[t.Q1_pct, t.Q2_pct, t.Q_pct, t.Q_verified_pct].map((v) => el("td", { class: "num", text: fmt(v, 1) })),
      el("td", { class: "num", text: done ? `${fmt(t.cycle_s_mean, 2)} / ${fmt(t.tray_s, 1)}` : "–" }),
      el("td", { class: "num", "data-col": "H_pct", text: done ? fmt(t.H_pct, 1) : "–",
                 title: done && t.H_pct === null ? "not weighed: enter the plug masses below the table" : "" }),
      el("td", { class: "survival" }, done ? [input, save] : "–"), el("td", { class: "num", text: fmt(t.M_pct, 1) }));
  });
  const empty = el("tr", {}, el("td", { colspan: 14, text: "No trays in this period." }));
  $("#tray-table").replaceChildren(el("thead", {}, head), el("tbody", {}, rows.length ? rows : [empty]));
  weighable(trays);
}

// the finished trays whose plugs may be weighed (newest first); the choice is kept across refreshes
function weighable(trays) {
  const select = $("#weigh-tray");
  const kept = select.value;
  const done = [...trays].reverse().filter((t) => t.status === "done");
  select.replaceChildren(...done.map((t) => el("option", { value: t.tray_id,
    text: `#${t.tray_id}` + (t.H_pct !== null ? ` (H ${fmt(t.H_pct, 1)} %)` : "") })));
  if (done.some((t) => String(t.tray_id) === kept)) select.value = kept;
  const operator = role() === "operator";
  for (const node of $$("#weigh-form input, #weigh-form select, #weigh-form button")) node.disabled = !operator || !done.length;
}

async function saveBreakage(event) {
  event.preventDefault();
  const message = $("#weigh-message");
  const trayId = Number($("#weigh-tray").value);
  const before = Number($("#weigh-before").value), after = Number($("#weigh-after").value);
  if (!trayId) { say(message, "No finished tray in this period to weigh.", "error"); return; }
  if (!(before > 0) || !(after > 0)) { say(message, "Enter both masses in grams (above 0).", "error"); return; }
  try {
    const answer = await post("/api/breakage", { tray_id: trayId, mass_before_g: before, mass_after_g: after });
    say(message, `Tray #${trayId}: ${before} g before, ${after} g after, H = ${pct(answer.tray.H_pct)}.`, "ok");
    refresh();
  } catch (err) {
    say(message, `Not saved: ${err.message}`, "error");
  }
}

async function saveSurvival(trayId, input) {
  const message = $("#stats-message");
  const alive = Number(input.value);
  if (input.value === "" || !Number.isInteger(alive)) { say(message, "Enter the number of living seedlings (a whole number).", "error"); return; }
  try {
    const answer = await post("/api/survival", { tray_id: trayId, alive });
    say(message, `Tray #${trayId}: ${alive} alive, survival M = ${pct(answer.tray.M_pct)}.`, "ok");
    refresh();
  } catch (err) {
    say(message, `Not saved: ${err.message}`, "error");
  }
}

export async function refresh() {
  const p = period();
  const [stats, hist] = await Promise.all([get("/api/statistics", p), get("/api/history", p)]);
  totals(stats.totals, stats.trays);
  table(stats.trays);
  plotted(hist);
  const empty = "no finished trays in this period yet";
  lineChart($("#plot-quality"), { x: hist.tray_id, unit: "%", yMin: 0, yMax: 100, empty, series: [
    { name: "Q", values: hist.Q_pct, colour: "#1f6f3f" }, { name: "Q1 culling", values: hist.Q1_pct, colour: "#e0a100" },
    { name: "Q2 replanting", values: hist.Q2_pct, colour: "#1565c0" }, { name: "Q after checks", values: hist.Q_verified_pct, colour: "#6a1b9a" }] });
  lineChart($("#plot-time"), { x: hist.tray_id, unit: " s", yMin: 0, empty, series: [
    { name: "per replaced cell", values: hist.cycle_s_mean, colour: "#c0392b" }, { name: "tray time", values: hist.tray_s, colour: "#455a64" }] });
  $("#csv-link").href = "/api/statistics.csv" + (Object.keys(p).length ? "?" + new URLSearchParams(p) : "");
}

// only the trays that have figures to plot (a tray on its way has none yet): drops the others' columns in place
function plotted(hist) {
  const keep = hist.tray_id.map((_, i) => hist.Q_pct[i] !== null || hist.tray_s[i] !== null);
  for (const [key, values] of Object.entries(hist)) if (Array.isArray(values)) hist[key] = values.filter((_, i) => keep[i]);
}

export function init() {
  $("#period").addEventListener("change", () => refresh().catch(reportTo("#stats-message")));
  $("#weigh-form").addEventListener("submit", saveBreakage);
}

export function render(snapshot, visible) {
  trayAtStation = snapshot.tray ? snapshot.tray.tray_id : null;
  const key = JSON.stringify([snapshot.totals, snapshot.trays_done, trayAtStation]);
  if (visible && key !== lastTrays) {
    lastTrays = key;
    clearTimeout(refreshTimer);
    refreshTimer = setTimeout(() => refresh().catch(reportTo("#stats-message")), 200);
  }
}

export function shown() { lastTrays = null; }
