// The top bar: the machine's state in words, the three links (screen, PLC, camera), active alarms, offline overlay.
import { $, clock } from "./ui.js";

export function render(snapshot) {
  const plcOk = ((snapshot.links || {}).plc || {}).ok; // offline: the last state read is no longer the machine's
  const state = snapshot.machine && plcOk ? snapshot.machine.state : "unknown";
  $("#state-badge").dataset.state = state;
  $("#state-words").textContent = snapshot.state_text ? snapshot.state_text.words : state;
  const links = snapshot.links || {};
  setLink("#link-plc", links.plc, "PLC");
  setLink("#link-camera", links.camera, "Camera");
  const alarms = snapshot.alarms || []; // the active ones
  const unseen = alarms.filter((a) => !a.acknowledged_t_s); // acknowledged ones stay listed under Alarms
  const banner = $("#alarm-banner");
  const plc = links.plc;
  const lost = plc && !plc.ok && plc.failures > 0; // the controller is gone: said in words even once acknowledged
  banner.hidden = unseen.length === 0 && !lost;
  banner.dataset.kind = lost ? "controller-lost" : "alarm";
  if (lost) {
    const others = unseen.filter((a) => a.name !== "PLC_LINK_LOST").length;
    banner.textContent = `The machine's controller does not answer since ${new Date(plc.since_t_s * 1000).toLocaleTimeString([], { hour12: false })}; check its power and cable. `
      + "This page stays up and the machine's computer keeps trying; it goes on from the controller's state once it answers."
      + (others ? ` (+${others} more: see Alarms)` : "");
  } else if (unseen.length) {
    const first = unseen[0];
    const todo = first.clear ? ` ${first.clear[0].toUpperCase()}${first.clear.slice(1)}.` : "";
    banner.textContent = `Alarm: ${first.text || first.name}.${todo}` + (unseen.length > 1 ? ` (+${unseen.length - 1} more: see Alarms)` : "");
  }
  const count = $("#alarm-count");
  count.hidden = alarms.length === 0;
  count.textContent = String(alarms.length);
}

function setLink(selector, link, name) {
  const node = $(selector);
  if (!link) { node.dataset.ok = "unknown"; return; }
  if (!link.ok && !link.failures) { // never tried yet (e.g. no tray pictured since the start): not a fault
    node.dataset.ok = "unknown";
    node.title = `${name}: not used yet`;
    return;
  }
  node.dataset.ok = String(Boolean(link.ok));
  node.title = link.ok ? `${name}: connected since ${clock(link.since_t_s)}` : `${name}: down since ${clock(link.since_t_s)}: ${link.last_error}`;
}

export function connection(online, attempts, reason) {
  const node = $("#link-browser");
  node.dataset.ok = String(online);
  node.title = online ? "this screen is connected to the machine's computer" : `no connection: ${reason || ""}`;
  $("#offline").hidden = online || attempts === 0;
  if (!online) {
    $("#offline-detail").textContent = `${reason || "connection lost"}. Reconnecting (attempt ${attempts})…`;
    for (const link of ["#link-plc", "#link-camera"]) $(link).dataset.ok = "unknown";
  }
}
