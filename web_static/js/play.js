// The play page: one WebSocket to /ws, create or join a game from the URL, draw every state,
// send arrow keys and space (spec server-and-study §1.3, §2, §3).
import { loadSprites } from './render.js';
import { GameView } from './game_view.js';

const $ = (id) => document.getElementById(id);

const params = new URLSearchParams(window.location.search);
const status = (text) => { $('status').textContent = text; };

let ws = null;
let view = null;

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
      view.start(msg, Math.max(200, window.innerWidth - 40), Math.max(200, window.innerHeight - 220));
      // The kitchen's cooking rule, in words, before the game starts.
      $('rule').textContent = msg.layout.old_dynamics
        ? 'In this kitchen a full pot starts cooking by itself as soon as it holds three ingredients.'
        : 'In this kitchen you press space at a full pot to start cooking it.';
      break;
    case 'state':
      if (msg.reward > 0) soupsServed += 1;
      view.onState(msg);
      break;
    case 'game_over': {
      const soups = countSoups();
      const why = { horizon: 'Time is up!', left: 'You left the game.', partner_left: 'Your partner left.' }[msg.reason]
        || `The game ended (${msg.reason.replace('_', ' ')}).`;
      view.end(`${why} Score: ${msg.score}`);
      $('summary-title').textContent = why;
      $('summary-text').textContent = `Your team served ${soups} soup${soups === 1 ? '' : 's'} for a score of ${msg.score} in ${msg.timestep} steps.`;
      $('summary').hidden = false;
      $('again').hidden = false;
      status(`Game over: ${msg.reason}. Final score ${msg.score}.`);
      break;
    }
    case 'error':
      status(`Server: ${msg.message}`);
      if (msg.fatal) $('again').hidden = false;
      break;
    default:
      break;
  }
}

// Soups served so far: delivery events are not on the plain state stream, so count the reward
// steps seen (each state message carries its step's reward).
let soupsServed = 0;
function countSoups() { return soupsServed; }

const TUTORIAL_GOALS = [
  'Step 1: put three onions into a pot, press space at it, then take a dish, take the soup and serve it.',
  'Step 2: serve a soup the order bar asks for (onions and tomatoes).',
  'Step 3: any soup counts here; the bonus order is worth more.',
  'Step 4: with an AI partner: split the work and serve as many soups as you can.',
];

function focusLost(kind) {
  send({ type: 'client_event', kind, client_ms: Date.now() });
  if (view.game && !view.over) $('focus-overlay').hidden = false;
}

// Read-only view for tests and the browser console.
window.goatDebug = {
  get state() { return view ? view.state : null; },
  get game() { return view ? view.game : null; },
  get over() { return view ? view.over : false; },
};

async function main() {
  status('Loading sprites…');
  const sprites = await loadSprites();
  view = new GameView(sprites, {
    board: $('board'), countdown: $('countdown'), overlay: $('overlay'), timeLeft: $('time-left'),
    score: $('score'), timestep: $('timestep'), orders: $('orders'), bonusOrders: $('bonus-orders'),
    bonusRow: $('bonus-row'), you: $('you'), layoutTitle: $('layout-title'),
  }, send, status);
  const proto = window.location.protocol === 'https:' ? 'wss' : 'ws';
  ws = new WebSocket(`${proto}://${window.location.host}/ws`);
  ws.onopen = () => send({ type: 'hello', protocol: 1, client: 'browser', role: 'player' });
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = (ev) => {
    if (!view.over) status(`Connection closed (${ev.code}). Reload to start again.`);
    $('again').hidden = false;
  };
  window.addEventListener('blur', () => focusLost('blur'));
  window.addEventListener('focus', () => send({ type: 'client_event', kind: 'focus', client_ms: Date.now() }));
  document.addEventListener('visibilitychange', () => {
    if (document.hidden) focusLost('hidden');
    else send({ type: 'client_event', kind: 'visible', client_ms: Date.now() });
  });
  $('focus-overlay').addEventListener('click', () => { $('focus-overlay').hidden = true; window.focus(); });
  const step = params.get('tutorial');
  if (step !== null && TUTORIAL_GOALS[Number(step)]) {
    $('tutorial-goal').textContent = TUTORIAL_GOALS[Number(step)];
    $('tutorial-goal').hidden = false;
    const next = Number(step) + 1;
    if (next < TUTORIAL_GOALS.length) {
      const layouts = ['tutorial_0', 'tutorial_1', 'tutorial_2', 'tutorial_3'];
      $('next-step').href = `/play?${new URLSearchParams({ layout: layouts[next], partner: next === 3 ? 'greedy' : 'stay', tutorial: String(next) })}`;
      $('next-step').hidden = false;
    }
  }
  $('again-button').addEventListener('click', () => window.location.reload());
  $('leave').addEventListener('click', () => { send({ type: 'leave' }); window.location.href = '/'; });
}

main().catch((err) => status(`Error: ${err.message}`));
