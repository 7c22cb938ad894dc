// The dashboard page: tabs from the URL hash, one live snapshot feeding every panel.
import * as alarms from "./alarms.js";
import * as control from "./control.js";
import * as header from "./header.js";
import * as images from "./images.js";
import * as live from "./live.js";
import * as machine from "./machine.js";
import * as params from "./params.js";
import * as stats from "./stats.js";
import { $$ } from "./ui.js";

const PANELS = { control, machine, parameters: params, images, statistics: stats, alarms };
let tab = "control";

function showTab(name) {
  tab = PANELS[name] ? name : "control";
  for (const node of $$("[data-panel]")) node.hidden = node.dataset.panel !== tab;
  for (const link of $$("[data-tab]")) {
    if (link.dataset.tab === tab) link.setAttribute("aria-current", "page");
    else link.removeAttribute("aria-current");
  }
  PANELS[tab].shown?.();
  const snapshot = live.current();
  if (snapshot) PANELS[tab].render(snapshot, true);
}

// the top bar's height, for what sticks below it (its height changes with the window's width)
function measureBar() {
  document.documentElement.style.setProperty("--bar-h", `${document.querySelector(".topbar").offsetHeight}px`);
}

function init() {
  measureBar();
  window.addEventListener("resize", measureBar);
  control.init();
  params.init();
  images.init();
  stats.init();
  alarms.init();
  window.addEventListener("hashchange", () => showTab(location.hash.slice(1)));
  showTab(location.hash.slice(1) || "control");
  live.subscribe((snapshot) => {
    header.render(snapshot);
    control.render(snapshot); // its buttons include the e-stop in the top bar
    for (const [name, panel] of Object.entries(PANELS)) {
      if (name !== "control" && name === tab) panel.render(snapshot, true);
    }
    if (tab !== "parameters") params.render(snapshot);
  });
  live.onConnection((online, attempts, reason) => {
    header.connection(online, attempts, reason);
    const snapshot = live.current();
    if (snapshot) control.render(snapshot);
  });
  live.start();
}

document.addEventListener("DOMContentLoaded", init);
