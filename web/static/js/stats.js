// Statistics: per tray and over a period (the paper's Q1, Q2, Q, H, M, cycle time, throughput), history plots,
// survival entry three days after replanting, CSV export of the same period.
import { get, post, role } from "./api.js";
import { lineChart } from "./chart.js";
import { $, el, fmt, say } from "./ui.js";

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
const TOTALS = [
  ["Trays", (t) => fmt(t.trays, 0)], ["Cells", (t) => fmt(t.cells, 0)], ["Healthy", (t) => fmt(t.healthy, 0)],
  ["Weak", (t) => fmt(t.weak, 0)], ["Empty", (t) => fmt(t.empty, 0)], ["Bad cells found (S)", (t) => fmt(t.failed_cells, 0)],
  ["Culled", (t) => fmt(t.culled, 0)], ["Replanted", (t) => fmt(t.replanted, 0)], ["Not culled (S1)", (t) => fmt(t.not_culled, 0)],
  ["Replant lost (S2)", (t) => fmt(t.replant_failed, 0)], ["Q1 culling", (t) => pct(t.Q1_pct)], ["Q2 replanting", (t) => pct(t.Q2_pct)],
  ["Q overall", (t) => pct(t.Q_pct)], ["Q after checks", (t) => pct(t.Q_verified_pct)], ["H substrate breakage", (t) => pct(t.H_pct)],
  ["M survival", (t) => pct(t.M_pct)], ["Cycle per cell", (t) => fmt(t.cycle_s_mean, 2, "s")], ["Time per tray", (t) => fmt(t.tray_s, 1, "s")],
  ["Throughput", (t) => fmt(t.throughput_trays_h, 1, "trays/h")],
];

function totals(t) {
  $("#totals").replaceChildren(...TOTALS.map(([label, f]) => el("div", {}, el("dt", { text: label }), el("dd", { text: f(t), "data-total": label }))));
}

function table(trays) {
  const operator = role() === "operator";
  const head = el("tr", {}, ["Tray", "Time", "Tray type", "Status", "Healthy", "Weak", "Empty", "Culled", "Replanted", "Failures",
    "Q1", "Q2", "Q", "Q checked", "Cycle", "Tray time", "Alive", "M"].map((h) => el("th", { text: h })));
  const rows = [...trays].reverse().map((t) => {
    const input = el("input", { type: "number", min: 0, max: t.cells, step: 1, value: t.survival_alive ?? "", "aria-label": `alive in tray ${t.tray_id}`, disabled: !operator });
    const save = el("button", { type: "button", class: "small", text: "Save", disabled: !operator, title: operator ? "" : "read-only login" });
    save.addEventListener("click", () => saveSurvival(t.tray_id, input));
    return el("tr", { "data-tray": t.tray_id },
      el("td", { text: `#${t.tray_id}` }), el("td", { text: new Date(t.captured_t_s * 1000).toLocaleString() }), el("td", { text: t.spec }),
      el("td", { text: t.status + (t.close_reason ? ` (${t.close_reason})` : "") }),
      ...[t.healthy, t.weak, t.empty, t.culled, t.replanted, (t.not_culled ?? 0) + (t.replant_failed ?? 0)].map((v) => el("td", { class: "num", text: fmt(v, 0) })),
      ...[t.Q1_pct, t.Q2_pct, t.Q_pct, t.Q_verified_pct].map((v) => el("td", { class: "num", text: pct(v) })),
      el("td", { class: "num", text: fmt(t.cycle_s_mean, 2, "s") }), el("td", { class: "num", text: fmt(t.tray_s, 1, "s") }),
      el("td", { class: "survival" }, input, " ", save), el("td", { class: "num", text: pct(t.M_pct) }));
  });
  $("#tray-table").replaceChildren(el("thead", {}, head), el("tbody", {}, rows));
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
  totals(stats.totals);
  table(stats.trays);
  lineChart($("#plot-quality"), { x: hist.tray_id, unit: "%", yMin: 0, yMax: 100, series: [
    { name: "Q", values: hist.Q_pct, colour: "#1f6f3f" }, { name: "Q1 culling", values: hist.Q1_pct, colour: "#e0a100" },
    { name: "Q2 replanting", values: hist.Q2_pct, colour: "#1565c0" }, { name: "Q after checks", values: hist.Q_verified_pct, colour: "#6a1b9a" }] });
  lineChart($("#plot-time"), { x: hist.tray_id, unit: " s", yMin: 0, series: [
    { name: "cycle per cell", values: hist.cycle_s_mean, colour: "#c0392b" }, { name: "tray time", values: hist.tray_s, colour: "#455a64" }] });
  $("#csv-link").href = "/api/statistics.csv" + (Object.keys(p).length ? "?" + new URLSearchParams(p) : "");
}

export function init() {
  $("#period").addEventListener("change", () => refresh().catch((e) => say($("#stats-message"), e.message, "error")));
}

export function render(snapshot, visible) {
  const key = JSON.stringify([snapshot.totals, snapshot.trays_done]);
  if (visible && key !== lastTrays) {
    lastTrays = key;
    clearTimeout(refreshTimer);
    refreshTimer = setTimeout(() => refresh().catch((e) => say($("#stats-message"), e.message, "error")), 200);
  }
}

export function shown() { lastTrays = null; }
