// Browser end-to-end test of a study: three participants (separate browser contexts, in
// parallel) open the Prolific link, consent, answer, read the instructions, fail the quiz once
// (one of them) and pass it, play the practice and two main rounds with synthetic key presses
// — one reloads the page in the middle of a round and resumes it — answer the final questions
// and reach the completion redirect. Nothing a participant receives names an agent.
// Usage: node study_test.mjs BASE_URL OUT_DIR
import { chromium } from 'playwright-core';
import assert from 'node:assert/strict';
import path from 'node:path';

const [base, outDir] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu'],
});
const SECRETS = ['greedy', 'hl_temp', 'typeone', 'typetwo', 'ai:', 'seed', 'checkpoint'];

async function participant(i) {
  const context = await browser.newContext({ viewport: { width: 1000, height: 800 } });
  const page = await context.newPage();
  const errors = [];
  const seen = [];
  page.on('pageerror', (e) => errors.push(e.message));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('response', async (r) => {
    if (!r.url().startsWith(base)) return;
    try { seen.push(await r.text()); } catch (e) { /* redirects have no body */ }
  });
  page.on('websocket', (ws) => ws.on('framereceived', (f) => seen.push(String(f.payload))));
  let redirected = null;
  await context.route('https://app.prolific.com/**', (route) => {
    redirected = route.request().url();
    route.fulfill({ status: 200, contentType: 'text/html', body: '<p>Prolific</p>' });
  });
  const shot = (name) => page.screenshot({ path: path.join(outDir, `p${i}-${name}.png`) });
  const stage = () => page.evaluate(() => window.goatDebug && window.goatDebug.stage);
  const waitStage = async (s) => {
    try {
      await page.waitForFunction((want) => window.goatDebug && window.goatDebug.stage === want, s, { timeout: 30000 });
    } catch (e) {
      await shot(`stuck-${s}`).catch(() => {});
      throw new Error(`waiting for stage ${s}, at ${await stage().catch(() => '?')}: ${e.message}`);
    }
  };

  await page.goto(`${base}/study/e2e?PROLIFIC_PID=e2epid${i}&STUDY_ID=E2E&SESSION_ID=sess${i}`);
  await waitStage('consent');
  if (i === 0) await shot('consent');
  await page.click('#agree');
  await waitStage('background');
  await page.check('input[name="gaming"][value="Weekly"]');
  if (i === 0) await shot('background');
  await page.click('#submit');
  await waitStage('instructions');
  if (i === 0) await shot('instructions');
  await page.click('#next');
  await page.click('#next');
  await waitStage('quiz');
  if (i === 1) {
    await page.check('input[name="cook"][value="I press space"]');
    await page.click('#submit');
    await page.waitForSelector('#retry');
    await shot('quiz-wrong');
    await page.click('#retry');
  }
  await page.check('input[name="cook"][value="By itself when full"]');
  await page.click('#submit');

  const playRound = async (label, reload) => {
    await page.waitForSelector('#start', { timeout: 30000 });
    if (i === 0) await shot(`${label}-before`);
    await page.click('#start');
    await page.waitForFunction(() => window.goatDebug.game !== null && !window.goatDebug.over, null, { timeout: 15000 });
    await page.waitForFunction(() => document.querySelector('#countdown').hidden, null, { timeout: 15000 });
    await page.click('#board');
    const keys = ['ArrowRight', 'ArrowUp', 'ArrowLeft', 'ArrowDown', 'Space'];
    let k = 0;
    let reloaded = false;
    for (;;) {
      const over = await page.evaluate(() => window.goatDebug.over);
      const s = await stage();
      if (over || (s !== 'practice' && s !== 'round')) break;
      const t = await page.evaluate(() => (window.goatDebug.state ? 1 : 0));
      if (reload && !reloaded && t) {
        const ts = await page.evaluate(() => Number(document.querySelector('#time-left').textContent));
        if (ts <= 6) {
          reloaded = true;
          await page.reload();
          await page.waitForSelector('#start', { timeout: 15000 });
          await page.click('#start');
          await page.waitForFunction(() => window.goatDebug.game !== null && window.goatDebug.game.resumed === true, null, { timeout: 15000 });
          await page.click('#board');
          continue;
        }
      }
      await page.keyboard.press(keys[k % keys.length]);
      k += 1;
      await page.waitForTimeout(120);
      if (i === 0 && k === 20) await shot(`${label}-playing`);
    }
    if (reload) assert.ok(reloaded, 'the reload did not happen');
    await page.waitForFunction((was) => window.goatDebug.stage !== was || document.querySelector('#start'), label === 'practice' ? 'practice' : 'round', { timeout: 20000 }).catch(() => {});
  };
  await waitStage('practice');
  await playRound('practice', false);
  await waitStage('round');
  await playRound('round1', i === 2);
  await page.waitForFunction(() => window.goatDebug.stage === 'round' && document.querySelector('#start'), null, { timeout: 30000 });
  await playRound('round2', false);
  await waitStage('final');
  await page.check('input[name="attention"][value="Disagree"]');
  await page.fill('textarea[name="comments"]', 'Nice <script>alert(1)</script>');
  if (i === 0) await shot('final');
  await page.click('#submit');
  await waitStage('done');
  await page.waitForSelector('#completion-code');
  assert.equal(await page.textContent('#completion-code'), 'E2E-DONE');
  if (i === 0) await shot('done');
  await page.waitForFunction(() => window.location.href.startsWith('https://app.prolific.com/'), null, { timeout: 10000 });
  assert.equal(redirected, 'https://app.prolific.com/submissions/complete?cc=E2E-DONE');
  for (const payload of seen)
    for (const secret of SECRETS)
      assert.ok(!payload.includes(secret), `participant ${i} received "${secret}": ${payload.slice(0, 200)}`);
  assert.deepEqual(errors, [], `participant ${i}: page errors: ${errors.join('; ')}`);
  await context.close();
  return seen.length;
}

let failed = false;
try {
  const counts = await Promise.all([0, 1, 2].map((i) => participant(i).catch((e) => {
    throw new Error(`participant ${i}: ${e.stack || e}`);
  })));
  console.log(`e2e study: 3 participants reached the completion redirect (${counts.join(', ')} payloads scanned); screenshots in ${outDir}`);
} catch (err) {
  failed = true;
  console.error(`e2e study FAILED: ${err.stack || err}`);
} finally {
  await browser.close();
}
process.exit(failed ? 1 : 0);
