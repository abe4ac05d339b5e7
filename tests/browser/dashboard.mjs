// End-to-end test of the dashboard in Debian's chromium (headless):
// submit a campaign, open its page while it runs, wait until the page itself
// (its DOM, updated by the live events) says the campaign is done, and check
// that every plot holds data points; then that the page reads at a glance:
// its height and width at 1400 px, each figure in its section, the summary
// equal to the fits table, a badge for every flag. Writes screenshots at
// 1400 and 400 px (dashboard-1400.png, dashboard-400.png).
//
// The server runs no local workers: the campaign waits, queued, until the
// page has loaded, when this script prints "page loaded" and the test starts
// a pilot. So the page sees every job finish, however fast the machine.
//
// usage: node dashboard.mjs BASE_URL ARTEFACT_DIR USER_DATA_DIR NAME:SECTION,...
import { chromium } from "playwright-core";

const [base, artefacts, userDataDir, figureSections] = process.argv.slice(2);
const sectionOf = Object.fromEntries(figureSections.split(",").map((p) => p.split(":")));
const expected = Object.keys(sectionOf);
// The page was one 14 000 px column at 1400 px; it must fit in a third.
const MAX_HEIGHT = 14000 / 3;
const spec = {
  name: "browser-e2e",
  description: "the dashboard end-to-end test",
  grid: { p0: [3.85], v0: [0.4, 0.55, 0.7], N: [16, 36, 64], seeds: 2 },
  run: { t_equil: 5, t_run: 400 },
  // The snapshot's lag left out: each job takes its own tau.
  observe: { t_lag_max: 100, origin_interval: 2, snapshot: true },
};
const submitted = await fetch(`${base}/api/campaigns`, { method: "POST", body: JSON.stringify(spec) });
if (submitted.status !== 201) throw new Error(`submit: ${submitted.status} ${await submitted.text()}`);
const { id } = await submitted.json();

const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--no-first-run"],
  viewport: { width: 1400, height: 1000 },
});
try {
  const page = await context.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  // Nothing the pages load may fail (the tab icon included).
  page.on("response", (r) => { if (r.status() >= 400) errors.push(`${r.status()} ${r.url()}`); });
  page.on("console", (m) => { if (m.type() === "error") errors.push(`console: ${m.text()}`); });
  await page.goto(`${base}/campaigns/${id}`);
  await page.waitForFunction(() => document.getElementById("state").dataset.state !== "");
  const initial = await page.getAttribute("#state", "data-state");
  if (initial === "done") throw new Error("the campaign finished before the page loaded: the test would not see live updates");
  console.log("page loaded");
  // No reload from here on: only the server-sent events can change the page.
  await page.waitForSelector('#state[data-state="done"]', { timeout: 180000 });
  const counts = await page.textContent("#counts");
  if (!counts.startsWith("18 done")) throw new Error(`the page shows ${counts}`);
  // The analysis of the last results follows them (its own live event):
  // wait for the table to hold all nine state points, and every plot points.
  const figures = ["fs", "chi4", "tau", "chi4_peak", "collapse_d", "collapse_s"];
  await page.waitForFunction(
    (names) =>
      document.querySelectorAll("#statepoints tbody tr").length === 9 &&
      Array.from(document.querySelectorAll("#statepoints tbody tr")).every((tr) => tr.children[3].textContent === "2") &&
      names.every((n) => document.querySelectorAll(`figure[data-name="${n}"] svg circle.point`).length > 0) &&
      // The monolayer of the last analysis: one panel per N (16 + 36 + 64 cells at least).
      document.querySelectorAll('figure[data-name="monolayer"] svg polygon.cell').length >= 116,
    figures,
    { timeout: 90000 },
  );
  // The page says when its latest refresh is on screen.
  await page.waitForSelector('body[data-drawn="true"]', { timeout: 60000 });
  // Every figure of the page is drawn: data, or the message that says what it lacks.
  const drawn = await page.evaluate(() =>
    Array.from(document.querySelectorAll("figure.plot")).map((f) => ({
      name: f.dataset.name,
      points: f.querySelectorAll("svg circle.point").length + f.querySelectorAll("svg polygon.cell").length,
      missing: f.querySelector("svg text.missing")?.textContent ?? null,
    })),
  );
  // Every figure of the registry, by name, once.
  const onPage = drawn.map((f) => f.name);
  const absent = expected.filter((n) => !onPage.includes(n));
  if (absent.length || onPage.length !== expected.length) {
    throw new Error(`the page has figures ${onPage.join(", ")}; expected ${expected.join(", ")}`);
  }
  // The monolayer: one panel per N, each cell a polygon (16 + 36 + 64 cells at least).
  const cells = await page.locator('figure[data-name="monolayer"] svg polygon.cell').count();
  if (cells < 116) throw new Error(`the monolayer shows ${cells} cells`);
  const blank = drawn.filter((f) => f.points === 0 && !f.missing);
  if (blank.length) throw new Error(`figures neither drawn nor explained: ${blank.map((f) => f.name).join(", ")}`);
  const points = {};
  for (const name of [...figures, "lengths"]) {
    points[name] = await page.locator(`figure[data-name="${name}"] svg circle.point`).count();
  }
  const rows = await page.locator("#statepoints tbody tr").count();
  if (rows !== 9) throw new Error(`state point table has ${rows} rows, not 9`);
  // The lengths table has a row per v0 with its flags cell; the fits table
  // shows each fit's source and flags.
  const lengthRows = await page.locator("#lengths tbody tr").count();
  if (lengthRows !== 3) throw new Error(`lengths table has ${lengthRows} rows, not 3`);
  // The reference v0's lengths are marked as the reference, not shown as a
  // measured 1 ± 0; no length cell shows an error as large as its value.
  const lengthCells = await page.locator("#lengths tbody tr td:nth-child(3)").allTextContents();
  const table = await (await fetch(`${base}/api/campaigns/${id}/lengths`)).json();
  for (const [k, l] of table.entries()) {
    const cell = lengthCells[k];
    if (l.xi_d === 1 && l.reference_v0 === l.v0 && cell !== "1 (reference v0)")
      throw new Error(`the reference v0 ${l.v0} shows xi_d as ${cell}`);
    const vague = l.xi_d_err === null || l.xi_d_err >= Math.abs(l.xi_d);
    if (l.xi_d !== null && l.reference_v0 !== l.v0 && vague && !cell.startsWith("undetermined"))
      throw new Error(`xi_d = ${l.xi_d} ± ${l.xi_d_err} shown as ${cell}`);
  }
  const fitSources = await page.locator("#fits tbody tr td:nth-child(3)").allTextContents();
  if (!fitSources.some((s) => s.startsWith("collapse plateau")) || !fitSources.some((s) => s.startsWith("N = ")))
    throw new Error(`fits table lacks the two conventions: ${fitSources.join(" | ")}`);
  // Every figure sits in the section of the registry.
  const misplaced = await page.evaluate((sections) =>
    Object.entries(sections).filter(([name, section]) =>
      document.querySelector(`figure[data-name="${name}"]`)?.closest("details.section")?.id !== section),
    sectionOf);
  if (misplaced.length) throw new Error(`figures outside their section: ${JSON.stringify(misplaced)}`);
  // A badge per flag, each row's kinds those of the table's flag_codes,
  // and the summary's counts those of the rows.
  const flagRows = await (await fetch(`${base}/api/campaigns/${id}/flags`)).json();
  const pairs = new Set();
  for (const table of ["statepoints", "lengths", "fits"]) {
    const api = await (await fetch(`${base}/api/campaigns/${id}/${table}`)).json();
    const shown = await page.evaluate((t) =>
      Array.from(document.querySelectorAll(`#${t} tbody tr`)).map((tr) =>
        Array.from(tr.lastElementChild.querySelectorAll(".badge")).map((b) => b.dataset.code)), table);
    const badgeCount = shown.flat().length;
    const flagCount = flagRows.filter((f) => f.table === table).length;
    if (badgeCount !== flagCount) throw new Error(`${table}: ${badgeCount} badges for ${flagCount} flags`);
    for (const [k, row] of api.entries()) {
      const codes = row.flag_codes ? row.flag_codes.split(" ") : [];
      const kinds = [...new Set(shown[k])];
      if (kinds.join(" ") !== codes.join(" ")) throw new Error(`${table} row ${k}: badges ${kinds} against flag_codes ${codes}`);
      if (!!row.flags !== codes.length > 0) throw new Error(`${table} row ${k}: flags '${row.flags}' with codes '${row.flag_codes}'`);
      for (const c of codes) pairs.add(`${table} ${k} ${c}`);
    }
  }
  // z's flags (the mct table) count in the summary too.
  const mct = await (await fetch(`${base}/api/campaigns/${id}/mct`)).json();
  for (const [k, row] of mct.entries()) {
    const codes = row.z.flag_codes ? row.z.flag_codes.split(" ") : [];
    if (codes.length !== new Set(flagRows.filter((f) => f.table === "mct" && f.p0 === row.p0).map((f) => f.code)).size) {
      throw new Error(`mct row ${k}: codes '${row.z.flag_codes}' against the flags table`);
    }
    for (const c of codes) pairs.add(`mct ${k} ${c}`);
  }
  const summaryCounts = await page.evaluate(() =>
    Array.from(document.querySelectorAll("#summary-flags .badge")).reduce((a, b) => a + Number(b.dataset.count), 0));
  if (summaryCounts !== pairs.size) throw new Error(`the summary counts ${summaryCounts} flags, the tables ${pairs.size}`);
  const flagged = flagRows.length;
  // The summary's numbers are the fits table's, cell for cell.
  const fitsApi = await (await fetch(`${base}/api/campaigns/${id}/fits`)).json();
  const fitCells = await page.evaluate(() =>
    Array.from(document.querySelectorAll("#fits tbody tr")).map((tr) => Array.from(tr.children).map((td) => td.textContent)));
  const summaryCells = await page.evaluate(() =>
    Array.from(document.querySelectorAll("#summary-fits [data-field]")).map((s) => ({ ...s.dataset, text: s.textContent })));
  if (summaryCells.length < 4) throw new Error(`the summary shows ${summaryCells.length} numbers`);
  for (const c of summaryCells) {
    const k = fitsApi.findIndex((f) => String(f.p0) === c.p0 && f.quantity === c.quantity && f.source === c.source);
    if (k < 0) throw new Error(`summary cell ${JSON.stringify(c)} has no fit`);
    const inTable = c.field === "vc" ? fitCells[k][4] : fitCells[k][3].replace(/^\S+ = /, "");
    // A fit with a fault (its own or an input's) is marked "*" in the summary.
    const fault = flagRows.some((f) => f.table === "fits" && f.fault && String(f.p0) === c.p0 && f.quantity === c.quantity && f.source === c.source);
    const marked = c.text.endsWith(" *");
    if (c.text !== "–" && marked !== fault) throw new Error(`summary ${JSON.stringify(c)}: marked ${marked}, a fault ${fault}`);
    const text = marked ? c.text.slice(0, -2) : c.text;
    if (text !== inTable && !(inTable === "–" && text === "–")) throw new Error(`summary ${JSON.stringify(c)} against the fits table's ${inTable}`);
  }
  // A click enlarges a figure.
  await page.click('figure[data-name="tau"] .svg');
  if (!(await page.locator("dialog#zoom[open] svg").count())) throw new Error("a click did not enlarge the figure");
  await page.keyboard.press("Escape");
  // The jobs, a page of them, and the filter by state.
  const jobRows = await page.locator("#job-rows tbody tr").count();
  if (jobRows !== 18) throw new Error(`the jobs table shows ${jobRows} rows`);
  await page.selectOption("#jobs-state", "failed");
  await page.waitForFunction(() => document.querySelectorAll("#job-rows tbody tr").length === 0);
  await page.selectOption("#jobs-state", "");
  await page.waitForFunction(() => document.querySelectorAll("#job-rows tbody tr").length === 18);
  // Pages of 10: 10, then the other 8 (none twice), then back to the first.
  const hashes = () => page.evaluate(() => Array.from(document.querySelectorAll("#job-rows tbody tr")).map((tr) => tr.children[0].textContent + tr.children[1].textContent + tr.children[2].textContent + tr.children[3].textContent));
  await page.selectOption("#jobs-limit", "10");
  await page.waitForFunction(() => document.querySelectorAll("#job-rows tbody tr").length === 10);
  const firstPage = await hashes();
  await page.click("#jobs-next");
  await page.waitForFunction(() => document.querySelectorAll("#job-rows tbody tr").length === 8);
  const secondPage = await hashes();
  if (new Set([...firstPage, ...secondPage]).size !== 18) throw new Error("the two pages of jobs overlap");
  if (!(await page.isDisabled("#jobs-next"))) throw new Error("a next page after the last");
  await page.click("#jobs-first");
  await page.waitForFunction(() => document.querySelectorAll("#job-rows tbody tr").length === 10);
  await page.selectOption("#jobs-limit", "50");
  await page.waitForFunction(() => document.querySelectorAll("#job-rows tbody tr").length === 18);
  // One p0: no p0 selector.
  if (!(await page.locator("#p0-choice").isHidden())) throw new Error("a p0 selector for one p0");
  // Every section open: the height, and nothing wider than the window
  // (a wide table scrolls in its own box).
  const layout = async () => page.evaluate(() => {
    for (const d of document.querySelectorAll("details")) d.open = true;
    const width = window.innerWidth;
    const wide = Array.from(document.querySelectorAll("body *"))
      // An SVG's shapes are clipped to it: the SVG itself is what counts.
      .filter((e) => !e.closest(".scroll") && !e.closest("dialog") && !(e instanceof SVGElement && e.tagName !== "svg"))
      .filter((e) => { const r = e.getBoundingClientRect(); return r.width > 0 && (r.right > width + 1 || r.left < -1); })
      .map((e) => `${e.tagName.toLowerCase()}${e.id ? "#" + e.id : ""}${e.className && typeof e.className === "string" ? "." + e.className : ""}`);
    return { height: document.documentElement.scrollHeight, scrollWidth: document.documentElement.scrollWidth, width, wide: wide.slice(0, 10) };
  });
  const wide = await layout();
  await page.screenshot({ path: `${artefacts}/dashboard-1400.png`, fullPage: true });
  if (wide.height > MAX_HEIGHT) throw new Error(`the page is ${wide.height} px tall at 1400 px (at most ${MAX_HEIGHT})`);
  if (wide.wide.length || wide.scrollWidth > wide.width) throw new Error(`wider than the window at 1400 px: ${JSON.stringify(wide)}`);
  await page.setViewportSize({ width: 400, height: 800 });
  const narrow = await layout();
  await page.screenshot({ path: `${artefacts}/dashboard-400.png`, fullPage: true });
  if (narrow.wide.length || narrow.scrollWidth > narrow.width) throw new Error(`wider than the window at 400 px: ${JSON.stringify(narrow)}`);
  const heights = { at1400: wide.height, at400: narrow.height };
  // ?live=false: the page draws once and opens no event stream, so a
  // headless browser's page settles.
  const still = await context.newPage();
  const streams = [];
  still.on("request", (r) => { if (r.url().includes("/api/events")) streams.push(r.url()); });
  await still.goto(`${base}/campaigns/${id}?live=false`);
  await still.waitForSelector('body[data-drawn="true"]', { timeout: 60000 });
  const stillPoints = await still.evaluate(() => document.querySelectorAll('figure[data-name="tau"] svg circle.point').length);
  if (!stillPoints) throw new Error("?live=false drew no tau points");
  if (streams.length) throw new Error(`?live=false followed the events: ${streams}`);
  await still.close();
  // The index reads done once the campaign is.
  await page.goto(`${base}/`);
  await page.waitForFunction((cid) => Array.from(document.querySelectorAll("#campaigns tbody tr"))
    .some((tr) => tr.firstChild.textContent === String(cid) && tr.dataset.state === "done"), id, { timeout: 30000 });
  // The API's page renders its routes from the generated document.
  await page.goto(`${base}/api/docs`);
  const docRoutes = await page.locator("h3 code").count();
  if (docRoutes < 20) throw new Error(`/api/docs lists ${docRoutes} routes`);
  if (errors.length) throw new Error(`page errors: ${errors.join("; ")}`);
  console.log(JSON.stringify({ campaign: id, initial, counts, points, rows, lengthRows, flagged, docRoutes, drawn, cells, heights }));
} finally {
  await context.close();
}
