// Parameters: a form built from the host's schema (type, range, unit, choices), desired vs in force, checked by
// the server with the configuration's own rules (its message is shown as is), and the pick success the paper's
// response surface predicts for the speeds, depth and moisture in the form, live as they change, with the good
// replacements per hour they give (core.operating_point) and a button that fills in the best operating point.
import { get, post, role } from "./api.js";
import { $, el, reportTo, say } from "./ui.js";

// plain names for the keys (the schema's doc explains the rest)
const LABELS = {
  "axes.x.working_speed_mm_s": "X speed, carrying a seedling",
  "axes.y.working_speed_mm_s": "Y speed, carrying a seedling",
  "axes.z.working_speed_mm_s": "Z speed, carrying a seedling",
  "pick.picking_depth_mm": "Picking depth",
  "pick.safe_height_mm": "Safe height above the trays",
  "pick.substrate_moisture_pct": "Substrate moisture",
  "tray.spec": "Tray (holes or ROWSxCOLS)",
  "cull.classes": "Cells to replace (classes)",
  "cull.confidence_min": "Least confidence to trust a cell",
  "cull.unsure_action": "An unsure cell is",
  "cull.verify_rounds": "Check-and-retry rounds",
  "cull.path_order": "Order of the cells",
  "classifier.weak_area_mm2": "Leaf area below which a seedling is weak",
  "classifier.healthy_area_mm2": "Leaf area from which a seedling is healthy",
  "camera.source": "Camera",
  "camera.roi": "Tray area in the picture",
};
const PREDICT = { x_speed_mm_s: "axes.x.working_speed_mm_s", z_speed_mm_s: "axes.z.working_speed_mm_s", depth_mm: "pick.picking_depth_mm", moisture_pct: "pick.substrate_moisture_pct" };

let schema = null;
let desired = {};
let applied = {};
let pending = {}; // the host's word on PLC parameters not in force yet: {key: {desired, in_force, status}}
const inputs = {};
let predictTimer = null;

const show = (v) => (Array.isArray(v) ? v.join(", ") : v === null || v === undefined ? "–" : String(v));

function makeInput(key, info) {
  const attrs = { id: `param-${key}`, name: key, "data-key": key };
  let input;
  if (info.choices) {
    input = el("select", attrs, info.choices.map((c) => el("option", { value: c, text: c })));
  } else if (info.type === "number" || info.type === "integer") {
    input = el("input", { ...attrs, type: "number", inputmode: "decimal", step: info.type === "integer" ? 1 : "any", min: info.min, max: info.max });
  } else if (info.type === "boolean") {
    input = el("input", { ...attrs, type: "checkbox" });
  } else {
    input = el("input", { ...attrs, type: "text" });
  }
  input.addEventListener("input", () => { markChanged(key); if (Object.values(PREDICT).includes(key) || key === "tray.spec") schedulePredict(); });
  return input;
}

function valueOf(key) {
  const info = schema[key];
  const input = inputs[key];
  if (info.type === "boolean") return input.checked;
  const text = input.value.trim();
  if (info.type === "number") return text === "" ? text : Number(text);
  if (info.type === "integer") return text === "" ? text : Number.isInteger(Number(text)) ? Number(text) : text;
  if (info.type.startsWith("list")) return text === "" ? [] : text.split(",").map((s) => s.trim()).filter(Boolean);
  return input.value;
}

function setValue(key, value) {
  const input = inputs[key];
  if (schema[key].type === "boolean") input.checked = Boolean(value);
  else input.value = Array.isArray(value) ? value.join(", ") : value ?? "";
}

function markChanged(key) {
  const same = JSON.stringify(valueOf(key)) === JSON.stringify(desired[key]);
  inputs[key].classList.toggle("changed", !same);
  inputs[key].classList.remove("invalid");
}

function build() {
  const rows = Object.entries(schema).map(([key, info]) => {
    inputs[key] = makeInput(key, info);
    const range = info.choices ? info.choices.join(" / ") : info.min !== null && info.min !== undefined ? `${info.min} … ${info.max} ${info.unit || ""}` : info.unit || "";
    return el("tr", { "data-key": key },
      el("td", {}, el("label", { for: inputs[key].id, text: LABELS[key] || key }), el("span", { class: "key", text: `${key} · ${info.doc || ""}` })),
      el("td", {}, inputs[key]),
      el("td", { class: "applied", "data-applied": key }),
      el("td", { class: "hint", text: `${range}${info.applied_by === "plc" ? " · by the machine" : " · next tray"}` }));
  });
  $("#param-rows").replaceChildren(...rows);
}

function fill({ force = false } = {}) {
  for (const key of Object.keys(schema)) {
    if (force || !inputs[key].classList.contains("changed")) { setValue(key, desired[key]); inputs[key].classList.remove("changed", "invalid"); }
    const cell = document.querySelector(`[data-applied="${key}"]`);
    const waiting = pending[key] ? pending[key].status : "";
    cell.textContent = show(applied[key]) + (waiting ? ` (${waiting})` : "");
  }
}

async function load() {
  const data = await get("/api/parameters");
  schema = data.schema;
  desired = data.desired;
  applied = data.applied;
  pending = data.pending || {};
  build();
  fill({ force: true });
  schedulePredict();
}

function schedulePredict() {
  clearTimeout(predictTimer);
  predictTimer = setTimeout(predict, 150);
}

async function predict() {
  const query = {};
  for (const [name, key] of Object.entries(PREDICT)) query[name] = valueOf(key);
  if (Object.values(query).some((v) => typeof v !== "number" || Number.isNaN(v))) {
    $("#predict-value").textContent = "–";
    return;
  }
  if (inputs["tray.spec"] && valueOf("tray.spec")) query.tray = valueOf("tray.spec");
  try {
    const p = await get("/api/predict", query);
    $("#predict-value").textContent = p.success_pct.toFixed(1);
    $("#predict-good").textContent = p.good_per_hour === undefined ? "–" : p.good_per_hour.toFixed(0);
    if (p.good_per_hour !== undefined) $("#predict-good-note").textContent = `Tray ${p.tray}: cycle ${p.cycle_s.toFixed(2)} s, first-pass Q ${p.first_pass_q_pct.toFixed(1)} %, after the retry rounds ${p.verified_q_pct.toFixed(1)} %.`;
    $("#predict-note").textContent = p.clamped.length
      ? `Outside the range the paper measured (${p.clamped.join(", ")}): the value at its edge is shown.`
      : "From the paper's response surface (Du, Gao & Si 2023), for the speeds, depth and moisture in the form.";
  } catch (err) {
    $("#predict-value").textContent = "–";
    $("#predict-note").textContent = err.message;
  }
}

// fill the form with plan-speeds' best for the tray and moisture in the form; the operator still presses Apply
async function useBest() {
  const message = $("#param-message");
  const query = { moisture_pct: valueOf("pick.substrate_moisture_pct") };
  if (inputs["tray.spec"] && valueOf("tray.spec")) query.tray = valueOf("tray.spec");
  say(message, "Planning…", "busy");
  try {
    const { plan } = await get("/api/operating-point", query);
    const best = { "axes.x.working_speed_mm_s": plan.best.x_speed_mm_s, "axes.y.working_speed_mm_s": plan.best.x_speed_mm_s,
      "axes.z.working_speed_mm_s": plan.best.z_speed_mm_s, "pick.picking_depth_mm": plan.best.depth_mm };
    for (const [key, value] of Object.entries(best)) if (inputs[key]) { setValue(key, value); markChanged(key); }
    schedulePredict();
    const edge = plan.at_range_edge.length ? ` At the edge of the measured range: ${plan.at_range_edge.join(", ")}.` : "";
    say(message, `Best for tray ${plan.tray}: ${plan.best.good_per_hour.toFixed(0)} good/h (paper optimum ${plan.paper.good_per_hour.toFixed(0)}). Press Apply to use it.${edge}`, "ok");
  } catch (err) {
    say(message, `No plan: ${err.message}`, "error");
  }
}

async function apply(event) {
  event.preventDefault();
  const message = $("#param-message");
  const changes = {};
  for (const key of Object.keys(schema)) if (inputs[key].classList.contains("changed")) changes[key] = valueOf(key);
  if (!Object.keys(changes).length) { say(message, "Nothing changed.", ""); return; }
  say(message, "Checking…", "busy");
  try {
    const answer = await post("/api/parameters", { changes });
    desired = answer.parameters.desired;
    applied = answer.parameters.applied;
    pending = answer.parameters.pending || {};
    fill({ force: true });
    const done = Object.entries(answer.changed).map(([k, v]) => `${LABELS[k] || k}: ${show(v.old)} → ${show(v.new)}`);
    say(message, done.length ? `Saved. ${done.join("; ")}` : "Saved (no value differed).", "ok");
  } catch (err) {
    const key = Object.keys(changes).find((k) => err.message.includes(k));
    if (key) inputs[key].classList.add("invalid");
    say(message, `Not saved: ${err.message}`, "error");
  }
}

export function init() {
  $("#param-form").addEventListener("submit", apply);
  $("#param-revert").addEventListener("click", () => { fill({ force: true }); schedulePredict(); say($("#param-message"), ""); });
  $("#param-best").addEventListener("click", () => useBest());
  if (role() !== "operator") {
    $("#param-apply").disabled = true;
    $("#param-apply").title = "read-only login";
  }
  load().catch(reportTo("#param-message"));
}

export function render(snapshot) {
  if (!schema || !snapshot.parameters) return;
  desired = snapshot.parameters.desired;
  applied = snapshot.parameters.applied;
  pending = snapshot.parameters.pending || {};
  fill();
}
