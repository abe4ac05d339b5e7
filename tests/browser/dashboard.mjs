// End-to-end test of the dashboard in Debian's chromium (headless):
// submit a campaign, open its page while it runs, wait until the page itself
// (its DOM, updated by the live events) says the campaign is done, and check
// that every plot holds data points. Writes a screenshot.
//
// usage: node dashboard.mjs BASE_URL SCREENSHOT.png USER_DATA_DIR FIGURE,NAMES,...
import { chromium } from "playwright-core";

const [base, screenshot, userDataDir, figureNames] = process.argv.slice(2);
const expected = figureNames.split(",");
const spec = {
  name: "browser-e2e",
  description: "the dashboard end-to-end test",
  grid: { p0: [3.85], v0: [0.4, 0.6, 0.9], N: [16, 36, 64], seeds: 2 },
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
      names.every((n) => document.querySelectorAll(`figure[data-name="${n}"] svg circle.point`).length > 0),
    figures,
    { timeout: 90000 },
  );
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
  const flagged = await page.locator("td.flag").allTextContents();
  await page.screenshot({ path: screenshot, fullPage: true });
  // The API's page renders its routes from the generated document.
  await page.goto(`${base}/api/docs`);
  const docRoutes = await page.locator("h3 code").count();
  if (docRoutes < 20) throw new Error(`/api/docs lists ${docRoutes} routes`);
  if (errors.length) throw new Error(`page errors: ${errors.join("; ")}`);
  console.log(JSON.stringify({ campaign: id, initial, counts, points, rows, lengthRows, flagged, docRoutes, drawn, cells }));
} finally {
  await context.close();
}
