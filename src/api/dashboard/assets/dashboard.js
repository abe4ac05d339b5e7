// The avmfss dashboard: loads the page's data, then follows the server-sent
// events of /api/events and refreshes what an event changes.
"use strict";

const page = document.body.dataset.page;
const campaignId = document.body.dataset.campaign;

function text(value, digits = 3) {
  if (value === null || value === undefined) return "–";
  if (typeof value === "number") return Number.isInteger(value) ? String(value) : value.toPrecision(digits);
  return String(value);
}

// A value whose error is as large as itself (its interval holds zero) is
// shown as undetermined, with the numbers beside it.
function withError(value, error) {
  if (value === null || value === undefined) return "–";
  if (error === null || error === undefined) return text(value);
  const both = `${text(value)} ± ${text(error, 2)}`;
  return error > 0 && error >= Math.abs(value) ? `undetermined (${both})` : both;
}

// A derived number (a fit's exponent, vc, amplitude, v_g; z) without an
// error is undetermined: the rule in the core dropped it, and the row's
// flags say why.
function derived(value, error) {
  if (value === null || value === undefined) return "–";
  if (error === null || error === undefined) return `undetermined (${text(value)})`;
  return withError(value, error);
}

function seconds(s) {
  if (s === null || s === undefined) return "–";
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

function rows(tbody, items, cells) {
  tbody.replaceChildren(...items.map((item) => {
    const tr = document.createElement("tr");
    for (const c of cells(item)) {
      const td = document.createElement("td");
      if (c instanceof Node) td.append(c);
      else td.textContent = c;
      tr.append(td);
    }
    return tr;
  }));
}

function bar(element, jobs) {
  const total = jobs.queued + jobs.running + jobs.done + jobs.failed + jobs.cancelled || 1;
  for (const state of ["done", "running", "failed"]) {
    element.querySelector(`.${state}`).style.width = `${(100 * jobs[state]) / total}%`;
  }
}

async function json(url) {
  const response = await fetch(url, { cache: "no-store" });
  if (!response.ok) throw new Error(`${url}: ${response.status}`);
  return response.json();
}

async function refreshIndex() {
  const campaigns = await json("/api/campaigns");
  document.getElementById("empty").hidden = campaigns.length > 0;
  const tbody = document.querySelector("#campaigns tbody");
  tbody.replaceChildren(...campaigns.map((c) => {
    const tr = document.createElement("tr");
    tr.dataset.state = c.state;
    const link = `<a href="/campaigns/${c.id}">${c.name.replace(/</g, "&lt;")}</a>`;
    const rate = c.mean_job_seconds ? `${(3600 * Math.max(1, c.active_workers) / c.mean_job_seconds).toFixed(1)} jobs/h` : "–";
    tr.innerHTML = `<td>${c.id}</td><td>${link}</td><td>${c.state}</td><td><div class="bar"><span class="done"></span><span class="running"></span><span class="failed"></span></div></td>` +
      `<td>${c.jobs.done} / ${c.jobs.running} / ${c.jobs.queued} / ${c.jobs.failed}</td><td>${rate}</td><td>${seconds(c.eta_seconds)}</td>`;
    bar(tr.querySelector(".bar"), c.jobs);
    return tr;
  }));
}

async function refreshProgress() {
  const c = await json(`/api/campaigns/${campaignId}`);
  const state = document.getElementById("state");
  state.textContent = c.state;
  state.dataset.state = c.state;
  document.getElementById("counts").textContent =
    `${c.jobs.done} done, ${c.jobs.running} running, ${c.jobs.queued} queued, ${c.jobs.failed} failed${c.jobs.cancelled ? `, ${c.jobs.cancelled} cancelled` : ""} of ${c.job_count}`;
  document.getElementById("eta").textContent = seconds(c.eta_seconds);
  // A failed refresh of the tables, and results refused by their checks.
  const problems = [];
  if (c.analysis_error) problems.push(`The tables are not up to date: ${c.analysis_error}`);
  if (c.bad_results > 0) problems.push(`${c.bad_results} delivered result(s) failed their checks and were refused (see the jobs' bad_result).`);
  const alert = document.getElementById("analysis-error");
  alert.textContent = problems.join(" ");
  alert.hidden = problems.length === 0;
  bar(document.getElementById("progress"), c.jobs);
  // Predicted against measured core-hours (the cost model, corrected by
  // the jobs done so far).
  if (c.cost) {
    const k = c.cost;
    document.getElementById("cost").textContent =
      `predicted ${text(k.predicted_core_hours)} core-h; done jobs ${text(k.done_measured_core_hours)} measured against ${text(k.done_predicted_core_hours)} predicted (x${text(k.factor, 2)}); ${text(k.remaining_core_hours)} core-h left`;
  }
  const t = c.target;
  document.getElementById("targets-section").hidden = !t;
  if (t) {
    document.getElementById("target-state").textContent = t.state;
    document.getElementById("target-summary").textContent =
      `${text(t.spent_core_hours)} core-h spent, ${text(t.projected_core_hours)} projected with the queued jobs`;
    const added = (p) => t.decisions.filter((d) => d.p0 === p.p0 && d.v0 === p.v0 && d.N === p.N).reduce((a, d) => a + d.jobs_added, 0);
    rows(document.querySelector("#targets tbody"), t.statepoints, (p) =>
      [p.p0, p.v0, p.N, p.seeds, p.pending, p.error_over_target == null ? "unknown" : text(p.error_over_target, 2), p.worst || "", added(p)]);
    rows(document.querySelector("#decisions tbody"), t.decisions, (d) => [d.p0, d.v0, d.N, d.jobs_added, d.reason]);
  }
  await refreshJobs();
}

// The jobs, a page at a time (of the rows chosen): `pages` holds the
// `after` of each page shown so far (the hash of the last row of the page
// before it).
const jobPages = { pages: [null], rows: [], asked: 0 };
async function refreshJobs() {
  // Only the latest question fills the table (a filter or page changed
  // while an earlier answer was on its way).
  const mine = ++jobPages.asked;
  // "next" pages from the rows on screen: not while they are being replaced.
  document.getElementById("jobs-next").disabled = true;
  const state = document.getElementById("jobs-state").value;
  const after = jobPages.pages[jobPages.pages.length - 1];
  const limit = Number(document.getElementById("jobs-limit").value);
  const query = new URLSearchParams({ limit: String(limit) });
  if (state) query.set("state", state);
  if (after) query.set("after", after);
  const jobs = await json(`/api/campaigns/${campaignId}/jobs?${query}`);
  if (mine !== jobPages.asked) return;
  jobPages.rows = jobs;
  rows(document.querySelector("#job-rows tbody"), jobs, (j) => [
    j.p0, j.v0, j.N, j.seed, j.state, text(j.t_run), j.extends ? j.extends.slice(0, 10) : "", j.attempts,
    j.wall_seconds == null ? "–" : seconds(j.wall_seconds) + (j.cpu_seconds == null ? "" : ` (${seconds(j.cpu_seconds)} CPU)`), j.done_by || "", j.error || j.bad_result || "",
  ]);
  const page = jobPages.pages.length;
  document.getElementById("jobs-page").textContent =
    jobs.length ? `page ${page}: ${jobs.length} job(s)` : (page > 1 ? "no more jobs" : "no jobs");
  document.getElementById("jobs-next").disabled = jobs.length < limit;
  document.getElementById("jobs-first").disabled = jobPages.pages.length === 1;
}

// A row's flags as badges (the kind's code, its sentence on hover); a click
// on the cell lists the sentences.
function badges(flags) {
  const cell = document.createElement("span");
  for (const f of flags) {
    const b = document.createElement("span");
    b.className = `badge ${f.fault ? "fault" : "warn"}`;
    b.dataset.code = f.code;
    b.textContent = f.code;
    b.title = f.text;
    cell.append(b);
  }
  return cell;
}

// The legend of a table's badges: each kind found in it, once.
function legend(element, flags) {
  const kinds = new Map();
  for (const f of flags) kinds.set(f.code, f);
  element.replaceChildren(...[...kinds.values()].map((f) => {
    const item = document.createElement("span");
    item.append(badges([{ ...f, text: f.label }]), ` ${f.label} `);
    return item;
  }));
  element.hidden = kinds.size === 0;
}

// The flags cells (the last of each row) open on a click to the sentences.
function expandable(tbody) {
  for (const tr of tbody.children) {
    const cell = tr.lastElementChild;
    cell.classList.add("flags");
    cell.addEventListener("click", () => {
      const open = cell.querySelector("ul");
      if (open) return open.remove();
      const list = document.createElement("ul");
      for (const b of cell.querySelectorAll(".badge")) {
        const li = document.createElement("li");
        li.textContent = `${b.dataset.code}: ${b.title}`;
        list.append(li);
      }
      cell.append(list);
    });
  }
}

// z carries the doubts of what it is made from: undetermined where it has
// no error, its flags' codes beside it and their sentences on hover.
function exponentCell(z) {
  const span = document.createElement("span");
  if (z.z === null) {
    span.textContent = "–";
    span.title = z.note || "";
    return span;
  }
  span.textContent = derived(z.z, z.z_err);
  if (z.flags) {
    span.textContent += " *";
    span.title = `${z.flag_codes}: ${z.flags}`;
  }
  return span;
}

// Per p0 and source: vc and the exponents of the fits table, z of the mct
// table; the state points done, flagged, failed; the flags by kind.
function summary(points, fits, mct, flags) {
  const sources = [];
  for (const f of fits) {
    const source = f.quantity === "xi_d" ? "collapse plateau" : f.source;
    if (!sources.some((s) => s.p0 === f.p0 && s.source === source)) sources.push({ p0: f.p0, source });
  }
  const cell = (p0, quantity, source, field) => {
    const f = fits.find((x) => x.p0 === p0 && x.quantity === quantity && x.source === source);
    const span = document.createElement("span");
    if (!f) return "";
    span.dataset.p0 = p0;
    span.dataset.quantity = quantity;
    span.dataset.source = source;
    span.dataset.field = field;
    const [value, error] = field === "vc" ? [f.vc, f.vc_err] : [f.exponent, f.exponent_err];
    if (value === null) {
      span.textContent = "–";
      span.title = f.note || "";
      return span;
    }
    span.textContent = derived(value, error);
    // A fit with a fault (its own, or one of its inputs') is no result as
    // is: marked, its sentences on hover.
    const faults = flags.filter((g) => g.table === "fits" && g.fault && g.p0 === p0 && g.quantity === quantity && g.source === source);
    if (faults.length) {
      span.textContent += " *";
      span.title = faults.map((g) => `${g.code}: ${g.text}`).join("\n");
    }
    return span;
  };
  rows(document.querySelector("#summary-fits tbody"), sources, ({ p0, source }) => {
    const plateau = source === "collapse plateau";
    const z = plateau ? mct.find((m) => m.p0 === p0)?.z : null;
    return [
      p0, source, cell(p0, "tau", source, "vc"), cell(p0, "tau", source, "exponent"), cell(p0, "chi4_peak", source, "exponent"),
      plateau ? cell(p0, "xi_d", "chi4 collapse", "exponent") : "",
      z ? exponentCell(z) : "", cell(p0, "d_eff", source, "exponent"),
    ];
  });
  const done = points.filter((p) => p.seeds > 0).length;
  const flagged = points.filter((p) => p.flags).length;
  const failed = points.filter((p) => p.seeds_failed > 0).length;
  document.getElementById("summary-points").textContent =
    `${points.length} state points: ${done} with results, ${flagged} flagged, ${failed} with failed seeds.`;
  // Each kind once per row it flags, across the tables (z's of mct too).
  const counts = new Map();
  const seen = new Set();
  for (const f of flags) {
    const row = `${f.table} ${f.p0} ${f.v0} ${f.N} ${f.quantity} ${f.source} ${f.code}`;
    if (seen.has(row)) continue;
    seen.add(row);
    const c = counts.get(f.code) || { ...f, count: 0, tables: new Set() };
    c.count += 1;
    c.tables.add(f.table);
    counts.set(f.code, c);
  }
  const element = document.getElementById("summary-flags");
  element.replaceChildren(...[...counts.values()].map((c) => {
    const item = document.createElement("span");
    const b = badges([{ ...c, text: `${c.label}: ${c.count} row(s) of ${[...c.tables].join(", ")}` }]);
    b.firstChild.dataset.count = c.count;
    item.append(b, ` ×${c.count} `);
    return item;
  }));
  if (!counts.size) element.textContent = "No flags.";
}

// Each refresh of the tables, and each drawing of the figures, counts:
// only the latest writes to the page (a p0 change redraws the figures, not
// the tables).
const asked = { tables: 0, figures: 0 };
async function refreshAnalysis() {
  const mine = ++asked.tables;
  const [points, lengths, fits, mct, flags] = await Promise.all([
    json(`/api/campaigns/${campaignId}/statepoints`),
    json(`/api/campaigns/${campaignId}/lengths`),
    json(`/api/campaigns/${campaignId}/fits`),
    json(`/api/campaigns/${campaignId}/mct`),
    json(`/api/campaigns/${campaignId}/flags`),
  ]);
  // A later refresh started meanwhile: its tables are the newer ones.
  if (mine !== asked.tables) return;
  const of = (table, match) => flags.filter((f) => f.table === table && match(f));
  rows(document.querySelector("#statepoints tbody"), points, (s) => [
    s.p0, s.v0, s.N, s.seeds_failed ? `${s.seeds} (+${s.seeds_failed} failed)` : s.seeds,
    (s.tau_is_lower_bound ? "> " : "") + withError(s.tau, s.tau_err),
    withError(s.chi4_peak, s.chi4_peak_err), text(s.t_peak), withError(s.d_eff, s.d_eff_err), text(s.shape_index, 4),
    badges(of("statepoints", (f) => f.p0 === s.p0 && f.v0 === s.v0 && f.N === s.N)),
  ]);
  // The lengths are 1 at the reference v0 by definition, not by
  // measurement; another v0's length without an error is no result either.
  const length = (l, value, error) => {
    if (value === null || value === undefined) return "–";
    // 1 by definition where it is pinned (the tau collapse may pin xi_s
    // elsewhere: then it is measured here).
    if (l.reference_v0 === l.v0 && value === 1) return "1 (reference v0)";
    if (error === null || error === undefined) return `undetermined (${text(value)}, no error)`;
    return withError(value, error);
  };
  rows(document.querySelector("#lengths tbody"), lengths, (l) => [
    l.p0, l.v0, length(l, l.xi_d, l.xi_d_err), withError(l.chi4_inf, l.chi4_inf_err),
    length(l, l.xi_s, l.xi_s_err), withError(l.tau_inf, l.tau_inf_err), length(l, l.xi_ratio, l.xi_ratio_err),
    `${text(l.collapse_quality, 2)}, ${text(l.collapse_quality_s, 2)}`,
    badges(of("lengths", (f) => f.p0 === l.p0 && f.v0 === l.v0)),
  ]);
  rows(document.querySelector("#fits tbody"), fits, (f) => {
    const cell = badges(of("fits", (g) => g.p0 === f.p0 && g.quantity === f.quantity && g.source === f.source));
    if (f.note) cell.append(` ${f.note}`);
    return [
      f.p0, f.quantity, f.source + (f.window ? ` (${f.window})` : ""),
      f.exponent === null ? "–" : `${f.exponent_name} = ${derived(f.exponent, f.exponent_err)}`,
      derived(f.vc, f.vc_err), derived(f.amplitude, f.amplitude_err), text(f.chi2_dof, 2), derived(f.v_g, f.v_g_err),
      f.dropped.map((d) => `v0 = ${d.v0}${d.N === null ? "" : `, N = ${d.N}`}: ${d.reason}`).join("; "),
      cell,
    ];
  });
  for (const table of ["statepoints", "lengths", "fits"]) {
    expandable(document.querySelector(`#${table} tbody`));
    legend(document.querySelector(`.legend[data-table="${table}"]`), flags.filter((f) => f.table === table));
  }
  summary(points, fits, mct, flags);
  p0Choice(points);
  await drawFigures(++asked.figures);
}

// With several p0, the figures can show one p0 at a time.
function p0Choice(points) {
  // The p0 values with results (a p0 whose every seed failed has no figure).
  const p0s = [...new Set(points.filter((p) => p.seeds > 0).map((p) => p.p0))];
  const select = document.getElementById("p0-view");
  const have = [...select.options].slice(1).map((o) => Number(o.value));
  if (have.join() !== p0s.join()) {
    const chosen = select.value;
    select.replaceChildren(select.options[0], ...p0s.map((p) => new Option(`p0 = ${p}`, String(p))));
    select.value = p0s.includes(Number(chosen)) ? chosen : "";
  }
  document.getElementById("p0-choice").hidden = p0s.length < 2;
}

// The line a figure shows in place of its frame when it draws nothing.
function noteOf(figure) {
  let note = figure.querySelector(".note");
  if (!note) {
    note = document.createElement("p");
    note.className = "note";
    figure.prepend(note);
  }
  return note;
}

async function drawFigures(mine) {
  document.body.dataset.drawn = "false";
  const p0 = document.getElementById("p0-view").value;
  for (const figure of document.querySelectorAll("figure.plot")) {
    const only = p0 && !("acrossP0" in figure.dataset) ? `?p0=${p0}` : "";
    const response = await fetch(`/api/campaigns/${campaignId}/figures/${figure.dataset.name}.svg${only}`, { cache: "no-store" });
    if (!response.ok) {
      // Say why rather than leave another choice's figure in place.
      const why = await response.json().then((b) => b.error, () => `${response.status}`);
      if (mine !== asked.figures) return;
      figure.querySelector(".svg").innerHTML = "";
      figure.classList.add("empty");
      noteOf(figure).textContent = `${figure.dataset.name}: not drawn (${why})`;
      continue;
    }
    const svg = await response.text();
    if (mine !== asked.figures) return;
    figure.querySelector(".svg").innerHTML = svg;
    // A figure without data is one line saying what it lacks, after the
    // drawn ones, instead of an empty frame.
    const missing = figure.querySelector("svg text.missing");
    const drawn = figure.querySelectorAll("svg circle.point, svg polygon.cell").length > 0;
    figure.classList.toggle("empty", !drawn && !!missing);
    noteOf(figure).textContent = !drawn && missing ? `${figure.dataset.name}: ${[...missing.querySelectorAll("tspan")].map((t) => t.textContent).join(" ") || missing.textContent}` : "";
  }
  // The latest refresh is on screen: what a headless browser waits for.
  if (mine === asked.figures) document.body.dataset.drawn = "true";
}

// A click on a figure shows it across the window, with its whole caption.
function zoomable() {
  const dialog = document.getElementById("zoom");
  for (const figure of document.querySelectorAll("figure.plot")) {
    figure.querySelector(".svg").addEventListener("click", () => {
      dialog.querySelector(".svg").innerHTML = figure.querySelector(".svg").innerHTML;
      dialog.querySelector(".caption").textContent = figure.querySelector("figcaption").firstChild.textContent.replace(/ · $/, "");
      dialog.showModal();
    });
  }
}

// Several events can arrive at once; refresh once for each burst.
function debounce(fn, ms) {
  let timer = null;
  return () => {
    clearTimeout(timer);
    timer = setTimeout(() => fn().catch(console.error), ms);
  };
}

function follow(handlers) {
  const events = new EventSource("/api/events");
  for (const [name, handler] of Object.entries(handlers)) {
    events.addEventListener(name, handler);
  }
}

if (page === "index") {
  refreshIndex().catch(console.error);
  const again = debounce(refreshIndex, 200);
  // A campaign reads done once its tables hold every result: the analysis
  // that follows the last job sends state_point events.
  follow({ job_done: again, job_failed: again, campaign: again, state_point: again });
} else if (page === "campaign") {
  const live = document.body.dataset.live !== "false";
  refreshProgress().catch(console.error);
  if (live) {
    refreshAnalysis().catch(console.error);
  } else {
    // No event will ask again: retry until the first analysis is served
    // (a 503 while it is built), then say drawn, or give up and say why.
    (async () => {
      for (let attempt = 0; ; attempt++) {
        try {
          await refreshAnalysis();
          return;
        } catch (e) {
          if (attempt >= 60) {
            document.body.dataset.drawn = "failed";
            console.error(e);
            return;
          }
          await new Promise((done) => setTimeout(done, 1000));
        }
      }
    })();
  }
  const progress = debounce(refreshProgress, 150);
  const analysis = debounce(refreshAnalysis, 300);
  const mine = (handler) => (event) => {
    const data = JSON.parse(event.data);
    if (!data.campaigns || data.campaigns.includes(Number(campaignId))) handler();
  };
  // ?live=false: drawn once, no event stream (a headless page settles).
  if (live) follow({
    job_done: mine(progress),
    job_failed: progress,
    state_point: (event) => { if (JSON.parse(event.data).campaign === Number(campaignId)) { analysis(); progress(); } },
    campaign: progress,
  });
  zoomable();
  document.getElementById("p0-view").addEventListener("change", () => drawFigures(++asked.figures).catch(console.error));
  for (const id of ["jobs-state", "jobs-limit"]) {
    document.getElementById(id).addEventListener("change", () => { jobPages.pages = [null]; refreshJobs().catch(console.error); });
  }
  document.getElementById("jobs-first").addEventListener("click", () => { jobPages.pages = [null]; refreshJobs().catch(console.error); });
  document.getElementById("jobs-next").addEventListener("click", (event) => {
    event.target.disabled = true;
    const last = jobPages.rows[jobPages.rows.length - 1];
    if (last) jobPages.pages.push(last.hash);
    refreshJobs().catch(console.error);
  });
  const token = document.getElementById("token");
  token.value = localStorage.getItem("avmfss-token") || "";
  document.getElementById("cancel").addEventListener("click", async () => {
    localStorage.setItem("avmfss-token", token.value);
    const headers = token.value ? { Authorization: `Bearer ${token.value}` } : {};
    const response = await fetch(`/api/campaigns/${campaignId}/cancel`, { method: "POST", headers });
    const body = await response.json();
    document.getElementById("action-result").textContent = response.ok ? "cancelled" : body.error;
    progress();
  });
}
