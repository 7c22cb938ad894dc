// The Control panel and the always-visible e-stop: buttons enabled from the snapshot's `controls`,
// each with the reason it is greyed out; every press goes to POST /api/command and its answer is shown right under
// the buttons that gave it (the group's [data-answer] line, a live region), so it is in sight on a tablet; the
// e-stop's just under the top bar, on every page.
// The e-stop goes to POST /api/estop, which every login may use (a viewer's too): stopping is never harder than starting.
import { post, role } from "./api.js";
import { $, $$, fmt, figures, say } from "./ui.js";
import { isOnline } from "./live.js";

const READ_ONLY = "read-only login"; // the note above the buttons says the rest
let pending = null; // the one ordinary command waiting for its answer (the e-stop never waits)

// the answer line for a press: the one of the button's group (a card, or the jog's fieldset), else the e-stop's
export function answerLine(button) {
  const group = button?.closest("[data-answers]");
  return (group && $(":scope > [data-answer]", group)) || $("#answer-estop");
}

export async function sendCommand(command, args = {}, { button = null, urgent = false } = {}) {
  const message = answerLine(button);
  if (!urgent && pending) { say(message, `still waiting for "${pending}"…`, "busy"); return null; }
  if (!urgent) pending = command;
  button?.classList.add("pending");
  try {
    const answer = command === "estop"
      ? await post("/api/estop", {}, { keepalive: true })
      : await post("/api/command", { command, ...args }, { keepalive: urgent });
    for (const other of $$("[data-answer]")) if (other !== message) say(other, ""); // one answer in sight: the latest
    say(message, `${label(command)}: ${answer.message}`, "ok");
    return answer;
  } catch (err) {
    for (const other of $$("[data-answer]")) if (other !== message) say(other, "");
    say(message, `${label(command)} refused: ${err.message}`, "error");
    return null;
  } finally {
    if (!urgent) pending = null;
    button?.classList.remove("pending");
  }
}

function label(command) {
  const button = document.querySelector(`[data-command="${command}"]`);
  return button ? button.textContent.trim() : command;
}

function jogStep() {
  const checked = document.querySelector('input[name="jog-step"]:checked');
  return checked ? Number(checked.value) : 10;
}

export function init() {
  for (const button of $$("[data-command]")) {
    const command = button.dataset.command;
    const urgent = command === "estop";
    // pointerdown for the e-stop: it goes out the moment the finger lands, not when it lifts
    button.addEventListener(urgent ? "pointerdown" : "click", (event) => {
      event.preventDefault();
      if (!button.disabled) sendCommand(command, {}, { button, urgent });
    });
    if (urgent) button.addEventListener("keydown", (e) => { if (e.key === "Enter" || e.key === " ") sendCommand("estop", {}, { button, urgent: true }); });
  }
  for (const button of $$("[data-jog]")) {
    button.addEventListener("click", () => {
      sendCommand("jog", { axis: button.dataset.jog, distance_mm: Number(button.dataset.sign) * jogStep() }, { button });
    });
  }
}

export function render(snapshot) {
  const controls = snapshot.controls || {};
  const viewer = role() !== "operator";
  const online = isOnline();
  for (const button of $$("[data-command]")) {
    const info = controls[button.dataset.command] || { enabled: false, why: "" };
    if (button.dataset.command === "estop") { button.disabled = false; continue; } // for every login, online or not
    const why = viewer ? READ_ONLY : !online ? "no connection" : info.why;
    button.disabled = viewer || !info.enabled || !online;
    button.title = button.disabled ? why : "";
    const caption = document.querySelector(`[data-why="${button.dataset.command}"]`);
    if (caption) caption.textContent = button.disabled ? why : "";
  }
  const jog = controls.jog || { enabled: false, why: "" };
  $("#jog").disabled = viewer || !jog.enabled;
  const jogWhy = $('[data-why="jog"]');
  if (jogWhy) jogWhy.textContent = viewer ? "(read-only login)" : jog.enabled ? "" : `(${jog.why})`;

  $("#state-help").textContent = snapshot.state_text ? snapshot.state_text.help : "";
  const m = snapshot.machine || {};
  const tray = snapshot.tray;
  figures($("#now-figures"), [
    ["Tray at the work station", tray ? `#${tray.tray_id} (${tray.rows * tray.cols} cells): ${phaseWords(tray)}` : "none"],
    ["Cells to replace in it", tray ? String(tray.cull.length) : "–"],
    ["Cells worked so far", fmt(m.cells_done, 0)],
    ["Culled / cull failed", m.state ? `${m.culled_ok} / ${m.cull_failed}` : "–"],
    ["Replanted / lost", m.state ? `${m.replanted_ok} / ${m.replant_failed}` : "–"],
    ["Supply seedlings left", fmt(m.supply_remaining, 0)],
    ["Trays pictured, on their way", String((snapshot.queued || []).length)],
    ["Trays finished since start", fmt(snapshot.trays_done, 0)],
    ["Classifier", snapshot.classifier ? snapshot.classifier.note : "–"],
  ]);
}

const PHASES = {
  starting: "job being sent", running: "being worked", releasing: "leaving the station", done: "done",
  held: "held for your look: see Images", "awaiting check": "its check by the camera after the job",
};

function phaseWords(tray) {
  const words = PHASES[tray.phase] || tray.phase;
  return tray.round ? `${words} (check round ${tray.round})` : words;
}
