// Browser end-to-end test: Debian chromium driven by playwright-core. Opens the lobby, starts a
// game against `greedy`, presses keys, checks that the chef moves and that score and time update,
// and saves a screenshot. Usage: node play_test.mjs BASE_URL OUT_DIR
import { chromium } from 'playwright-core';
import assert from 'node:assert/strict';
import path from 'node:path';

const [base, outDir] = process.argv.slice(2);
if (!base || !outDir) {
  console.error('usage: node play_test.mjs BASE_URL OUT_DIR');
  process.exit(2);
}

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu'],
});
let failed = false;
try {
  const page = await browser.newPage({ viewport: { width: 1000, height: 760 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });

  await page.goto(`${base}/`);
  await page.waitForSelector('#layout option', { state: 'attached' });
  await page.selectOption('#layout', 'cramped_room');
  await page.selectOption('#partner', 'greedy');
  await page.selectOption('#seat', '0');
  await page.screenshot({ path: path.join(outDir, 'lobby.png') });
  await Promise.all([page.waitForURL(/\/play\?/), page.click('#start')]);

  // game_start arrives, then the countdown ends.
  await page.waitForFunction(() => window.goatDebug && window.goatDebug.game !== null, null, { timeout: 15000 });
  const game = await page.evaluate(() => window.goatDebug.game);
  assert.equal(game.layout.name, 'cramped_room');
  assert.deepEqual(game.you, [0]);
  assert.equal(game.seats[1].agent, 'greedy');
  const start = game.state.players[0];
  await page.waitForFunction(() => document.querySelector('#countdown').hidden, null, { timeout: 15000 });
  const timeBefore = Number(await page.textContent('#time-left'));
  await page.click('#board'); // focus the page

  // Walk to (3, 1), out of the greedy partner's way to the pot (2, 0), the dishes (1, 3) and
  // the serving counter (3, 3); the partner may be in the way, so steer by the state we see.
  const pos = () => page.evaluate(() => window.goatDebug.state.players[0]);
  let moved = false;
  for (let i = 0; i < 40; i += 1) {
    const p = await pos();
    if (p.position[0] !== start.position[0] || p.position[1] !== start.position[1]) moved = true;
    if (p.position[0] === 3 && p.position[1] === 1) break;
    const key = p.position[0] < 3 ? (i % 5 === 4 ? 'ArrowUp' : 'ArrowRight') : 'ArrowUp';
    await page.keyboard.press(key);
    await page.waitForTimeout(Math.max(2 * game.tick_ms, 200));
  }
  assert.ok(moved, 'the chef did not move after arrow keys');
  // Facing east at (3, 1) is the onion dispenser (4, 1): space picks an onion up.
  await page.keyboard.press('ArrowRight');
  await page.waitForTimeout(Math.max(2 * game.tick_ms, 200));
  await page.keyboard.press('Space');
  await page.waitForFunction(() => window.goatDebug.state.players[0].held_object !== null, null,
    { timeout: 5000 });
  const held = (await pos()).held_object.name;

  // Time goes down and the greedy partner eventually delivers a soup.
  await page.waitForFunction((t) => Number(document.querySelector('#time-left').textContent) < t,
    timeBefore, { timeout: 10000 });
  await page.waitForFunction(() => Number(document.querySelector('#score').textContent) > 0, null,
    { timeout: 90000 });
  const hud = { time: await page.textContent('#time-left'), score: await page.textContent('#score') };
  await page.screenshot({ path: path.join(outDir, 'play.png') });
  // The game-over screen: a plain summary and "play again" (leave ends the game at once).
  await page.click('#leave');
  await page.waitForURL(`${base}/`);
  // Phone width: the lobby, replay, instructions and tutorial pages fit 390 px.
  const phone = await browser.newPage({ viewport: { width: 390, height: 844 } });
  phone.on('pageerror', (e) => errors.push(e.message));
  for (const p of ['/', '/replay', '/instructions', '/tutorial', '/play?layout=tutorial_0&partner=stay&tutorial=0']) {
    await phone.goto(`${base}${p}`);
    await phone.waitForTimeout(600);
    const width = await phone.evaluate(() => document.documentElement.scrollWidth);
    assert.ok(width <= 390, `${p} is ${width} px wide at a 390-px viewport`);
  }
  assert.match(await phone.textContent('#rule'), /press space at a full pot/);
  assert.match(await phone.textContent('#tutorial-goal'), /Step 1/);
  await phone.screenshot({ path: path.join(outDir, 'tutorial-390.png') });
  await phone.goto(`${base}/`);
  await phone.waitForSelector('#replays tr');
  assert.match(await phone.textContent('#replays'), /Cramped Room/);
  await phone.screenshot({ path: path.join(outDir, 'lobby-390.png'), fullPage: true });
  assert.deepEqual(errors, [], `page errors: ${errors.join('; ')}`);
  console.log(`e2e ok: chef moved from [${start.position}] and picked up ${held}, time ${timeBefore} -> ${hud.time}, score ${hud.score}; screenshots in ${outDir}`);
} catch (err) {
  failed = true;
  try {
    const pages = browser.contexts().flatMap((c) => c.pages());
    if (pages.length) await pages[0].screenshot({ path: path.join(outDir, 'failure.png') });
  } catch (e) { /* the page may be gone */ }
  console.error(`e2e FAILED: ${err.stack || err}`);
} finally {
  await browser.close();
}
process.exit(failed ? 1 : 0);
