// Alarms and link health: every link on its own row (screen ↔ computer, computer ↔ PLC, cameras), then the
// alarm list (PLC's and host's) with what to do about each and an Acknowledge button.
import { get, post, role } from "./api.js";
import { isOnline } from "./live.js";
import { $, clock, el, headRow, reportTo, say } from "./ui.js";

let lastKey = null;

function health(snapshot) {
  const links = snapshot.links || {};
  const rows = [["Screen ↔ machine's computer", { ok: isOnline(), target: location.host, last_error: isOnline() ? "" : "no live stream" }]];
  rows.push(["Computer ↔ PLC", links.plc], ["Computer ↔ camera", links.camera]);
  if (links.verify_camera) rows.push(["Computer ↔ work-station camera", links.verify_camera]);
  $("#health-table").replaceChildren(
    headRow(["Connection", "State", "Since", "Address", "Last error"]),
    ...rows.map(([name, link]) => el("tr", { "data-link": name },
      el("td", { text: name }),
      el("td", { text: !link ? "unknown" : link.ok ? "connected" : link.failures === 0 ? "not used yet" : "DOWN" }),
      el("td", { text: link && link.since_t_s ? clock(link.since_t_s) : "–" }),
      el("td", { class: "address", text: link ? link.target || "" : "" }),
      el("td", { text: link && !link.ok ? link.last_error || "" : link && link.reads_per_s ? `${link.reads_per_s} readings/s` : "" }))));
}

async function refresh() {
  const { alarms } = await get("/api/alarms", { active_only: $("#alarms-active-only").checked ? 1 : 0 });
  const operator = role() === "operator";
  const head = headRow(["Time", "From", "Alarm", "What to do", "State", "Acknowledged", ""]);
  const rows = alarms.map((a) => {
    const ack = a.acknowledged_t_s
      ? null
      : el("button", { type: "button", class: "small", text: "Acknowledge", disabled: !operator, title: operator ? "" : "read-only login" });
    ack?.addEventListener("click", () => acknowledge(a.id));
    return el("tr", { class: a.active ? "active-alarm" : "", "data-alarm": a.id },
      el("td", { text: clock(a.raised_t_s) }), el("td", { text: a.source === "plc" ? "machine" : "computer" }),
      el("td", {}, el("b", { text: a.name }), el("br"), a.text || ""), el("td", { text: a.clear || "" }),
      el("td", { text: a.active ? "active" : `cleared ${clock(a.cleared_t_s)}` }),
      el("td", { text: a.acknowledged_t_s ? `${a.acknowledged_by} ${clock(a.acknowledged_t_s)}` : "no" }), el("td", {}, ack));
  });
  $("#alarm-table").replaceChildren(el("thead", {}, head), el("tbody", {}, rows.length ? rows : [el("tr", {}, el("td", { colspan: 7, text: "No alarms." }))]));
}

async function acknowledge(id) {
  try {
    await post("/api/alarms/acknowledge", { alarm_id: id });
    say($("#alarm-message"), `Alarm ${id} acknowledged.`, "ok");
    refresh();
  } catch (err) {
    say($("#alarm-message"), err.message, "error");
  }
}

export function init() {
  $("#alarms-active-only").addEventListener("change", () => refresh().catch(reportTo("#alarm-message")));
}

export function render(snapshot, visible) {
  if (!visible) return;
  health(snapshot);
  const key = JSON.stringify(snapshot.alarms || []);
  if (key !== lastKey) { lastKey = key; refresh().catch(reportTo("#alarm-message")); }
}

export function shown() { lastKey = null; }
