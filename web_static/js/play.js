// The play page: one WebSocket to /ws, create or join a game from the URL, draw every state,
// send arrow keys and space (spec server-and-study §1.3, §2, §3).
import { BoardRenderer, loadSprites, orderIcon } from './render.js';

const KEYS = { ArrowUp: 'UP', ArrowDown: 'DOWN', ArrowRight: 'RIGHT', ArrowLeft: 'LEFT', Space: 'SPACE' };
const $ = (id) => document.getElementById(id);

const params = new URLSearchParams(window.location.search);
const status = (text) => { $('status').textContent = text; };

let ws = null;
let sprites = null;
let board = null;
let game = null; // game_start message
let state = null;
let prevState = null;
let stateAt = 0;
let repeatSentForState = false;
let countdownEnd = 0;
let markerUntil = 0;
let popup = null;
let over = false;

function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
}

function seatSpec(partner) {
  if (partner === 'open') return { kind: 'open' };
  return { kind: 'agent', agent: partner };
}

function createMessage() {
  const layout = params.get('layout') || 'cramped_room';
  const partner = params.get('partner') || 'greedy';
  const seat = params.get('seat') === '1' ? 1 : 0;
  if (partner === 'watch') {
    const a = params.get('agent0') || 'greedy';
    const b = params.get('agent1') || 'greedy';
    return { type: 'create', layout, seats: [seatSpec(a), seatSpec(b)] };
  }
  const seats = seat === 0 ? [{ kind: 'me' }, seatSpec(partner)] : [seatSpec(partner), { kind: 'me' }];
  return { type: 'create', layout, seats };
}

function onMessage(msg) {
  switch (msg.type) {
    case 'welcome':
      if (params.get('join')) send({ type: 'join', game_id: params.get('join') });
      else send(createMessage());
      status('Starting…');
      break;
    case 'waiting':
      status(msg.game_id ? `Waiting for a partner. Game id: ${msg.game_id} (share /play?join=${msg.game_id})` : 'Waiting…');
      $('game-id').textContent = msg.game_id || '';
      break;
    case 'game_start':
      startGame(msg);
      break;
    case 'state':
      if (!game || msg.game_id !== game.game_id) break;
      prevState = state;
      state = msg.state;
      stateAt = performance.now();
      repeatSentForState = false;
      if (msg.reward > 0) {
        const serve = findServe(prevState, state);
        popup = { ...serve, text: `+${msg.reward}`, until: performance.now() + 1000 };
      }
      updateHud(msg);
      break;
    case 'game_over':
      over = true;
      $('overlay').textContent = `Game over (${msg.reason.replace('_', ' ')}). Score: ${msg.score}`;
      $('overlay').hidden = false;
      $('again').hidden = false;
      status(`Game over: ${msg.reason}. Final score ${msg.score}.`);
      break;
    case 'error':
      status(`Server: ${msg.message}`);
      if (msg.fatal) $('again').hidden = false;
      break;
    default:
      break;
  }
}

// Where a "+20" pop-up goes: the serving cell next to the chef who delivered.
function findServe(before, after) {
  const terrain = game.layout.terrain;
  for (const p of (before || after).players) {
    const [x, y] = p.position;
    const [dx, dy] = p.orientation;
    const fx = x + dx;
    const fy = y + dy;
    if (terrain[fy] && terrain[fy][fx] === 'S') return { x: fx, y: fy };
  }
  return { x: 0, y: 0 };
}

function startGame(msg) {
  game = msg;
  state = msg.state;
  prevState = null;
  over = false;
  const colors = msg.colors;
  board = new BoardRenderer($('board'), sprites, msg.layout, colors);
  const maxW = Math.max(200, window.innerWidth - 40);
  const maxH = Math.max(200, window.innerHeight - 220);
  board.fit(maxW, maxH);
  $('layout-title').textContent = msg.layout.title;
  const you = msg.you;
  const chefs = you.length ? `You are the chef with the ${colors[you[0]]} hat.` : 'You are watching.';
  $('you').textContent = chefs;
  const orders = $('orders');
  orders.replaceChildren();
  for (const o of msg.state.all_orders) orders.appendChild(orderIcon(sprites, o.ingredients));
  const bonus = $('bonus-orders');
  bonus.replaceChildren();
  for (const o of msg.state.bonus_orders) bonus.appendChild(orderIcon(sprites, o.ingredients));
  $('bonus-row').hidden = msg.state.bonus_orders.length === 0;
  countdownEnd = performance.now() + msg.countdown_ms;
  markerUntil = countdownEnd + 2000;
  $('overlay').hidden = true;
  updateHud(msg);
  status(msg.countdown_ms > 0 ? 'Get ready…' : 'Playing');
}

function updateHud(msg) {
  $('time-left').textContent = String(Math.ceil(msg.time_left - 1e-9));
  $('score').textContent = String(msg.score);
  $('timestep').textContent = String(msg.timestep);
}

function chefPositions(now) {
  if (!prevState || !game) return null;
  const dur = Math.min(100, 0.6 * game.tick_ms);
  const a = Math.min(1, (now - stateAt) / dur);
  if (a >= 1) return null;
  return state.players.map((p, i) => {
    const q = prevState.players[i].position;
    return [q[0] + (p.position[0] - q[0]) * a, q[1] + (p.position[1] - q[1]) * a];
  });
}

function frameLoop(now) {
  if (board && state) {
    const overlays = {};
    if (game.you.length && now < markerUntil) overlays.marker = game.you[0];
    if (popup && now < popup.until) overlays.popup = popup;
    board.draw(state, chefPositions(now), overlays);
    const left = countdownEnd - now;
    const cd = $('countdown');
    if (left > 0 && !over) {
      cd.hidden = false;
      cd.textContent = String(Math.ceil(left / 1000));
    } else if (!cd.hidden) {
      cd.hidden = true;
      if (!over) status('Playing');
    }
  }
  requestAnimationFrame(frameLoop);
}

function onKeyDown(e) {
  const action = KEYS[e.code];
  if (!action || e.ctrlKey || e.altKey || e.metaKey) return;
  const el = document.activeElement;
  if (el && (el.tagName === 'INPUT' || el.tagName === 'SELECT' || el.tagName === 'TEXTAREA')) return;
  e.preventDefault();
  if (!game || over || !game.you.length) return;
  if (e.repeat) {
    if (repeatSentForState) return; // at most one auto-repeat per received state
    repeatSentForState = true;
  }
  send({ type: 'action', action, repeat: e.repeat, client_ms: Date.now() });
}

function focusLost(kind) {
  send({ type: 'client_event', kind, client_ms: Date.now() });
  if (game && !over) $('focus-overlay').hidden = false;
}

// Read-only view for tests and the browser console.
window.goatDebug = {
  get state() { return state; },
  get game() { return game; },
  get over() { return over; },
};

async function main() {
  status('Loading sprites…');
  sprites = await loadSprites();
  const proto = window.location.protocol === 'https:' ? 'wss' : 'ws';
  ws = new WebSocket(`${proto}://${window.location.host}/ws`);
  ws.onopen = () => send({ type: 'hello', protocol: 1, client: 'browser', role: 'player' });
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = (ev) => {
    if (!over) status(`Connection closed (${ev.code}). Reload to start again.`);
    $('again').hidden = false;
  };
  window.addEventListener('keydown', onKeyDown);
  window.addEventListener('blur', () => focusLost('blur'));
  window.addEventListener('focus', () => send({ type: 'client_event', kind: 'focus', client_ms: Date.now() }));
  document.addEventListener('visibilitychange', () => {
    if (document.hidden) focusLost('hidden');
    else send({ type: 'client_event', kind: 'visible', client_ms: Date.now() });
  });
  $('focus-overlay').addEventListener('click', () => { $('focus-overlay').hidden = true; window.focus(); });
  $('leave').addEventListener('click', () => { send({ type: 'leave' }); window.location.href = '/'; });
  requestAnimationFrame(frameLoop);
}

main().catch((err) => status(`Error: ${err.message}`));
