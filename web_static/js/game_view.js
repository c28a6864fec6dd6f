// One game on the page: draws every state on the canvas, the HUD (time, score, orders), the
// countdown and the "+20" pop-ups, and sends arrow keys and space as actions (spec
// server-and-study §1.3, §3). Used by the free-play page and the study page.
import { BoardRenderer, orderIcon } from './render.js';

const KEYS = { ArrowUp: 'UP', ArrowDown: 'DOWN', ArrowRight: 'RIGHT', ArrowLeft: 'LEFT', Space: 'SPACE' };

export class GameView {
  // el: {board, countdown, overlay, focusOverlay, timeLeft, score, timestep?, orders, bonusOrders,
  // bonusRow, you?, layoutTitle?}; send(msg) sends a protocol message; onStatus(text).
  constructor(sprites, el, send, onStatus = () => {}) {
    this.sprites = sprites;
    this.el = el;
    this.send = send;
    this.onStatus = onStatus;
    this.board = null;
    this.game = null; // game_start message
    this.state = null;
    this.prevState = null;
    this.stateAt = 0;
    this.repeatSentForState = false;
    this.countdownEnd = 0;
    this.markerUntil = 0;
    this.popup = null;
    this.over = false;
    this.paused = false;
    this.onKeyDown = this.onKeyDown.bind(this);
    window.addEventListener('keydown', this.onKeyDown);
    this.frame = this.frame.bind(this);
    requestAnimationFrame(this.frame);
  }

  start(msg, maxW, maxH) {
    this.game = msg;
    this.state = msg.state;
    this.prevState = null;
    this.over = false;
    this.paused = false;
    const colors = msg.colors;
    this.board = new BoardRenderer(this.el.board, this.sprites, msg.layout, colors);
    this.board.fit(maxW, maxH);
    if (this.el.layoutTitle) this.el.layoutTitle.textContent = msg.layout.title;
    if (this.el.you) {
      this.el.you.textContent = msg.you.length ? `You are the chef with the ${colors[msg.you[0]]} hat.` : 'You are watching.';
    }
    this.el.orders.replaceChildren();
    for (const o of msg.state.all_orders) this.el.orders.appendChild(orderIcon(this.sprites, o.ingredients));
    this.el.bonusOrders.replaceChildren();
    for (const o of msg.state.bonus_orders) this.el.bonusOrders.appendChild(orderIcon(this.sprites, o.ingredients));
    this.el.bonusRow.hidden = msg.state.bonus_orders.length === 0;
    this.countdownEnd = performance.now() + msg.countdown_ms;
    this.markerUntil = this.countdownEnd + 2000;
    this.el.overlay.hidden = true;
    this.hud(msg);
    this.onStatus(msg.countdown_ms > 0 ? 'Get ready…' : 'Playing');
  }

  onState(msg) {
    if (!this.game || msg.game_id !== this.game.game_id) return;
    this.prevState = this.state;
    this.state = msg.state;
    this.stateAt = performance.now();
    this.repeatSentForState = false;
    if (msg.reward > 0) {
      const serve = this.findServe(this.prevState, this.state);
      this.popup = { ...serve, text: `+${msg.reward}`, until: performance.now() + 1000 };
    }
    this.hud(msg);
  }

  pause(text) {
    this.paused = true;
    this.el.overlay.textContent = text;
    this.el.overlay.hidden = false;
  }

  end(text) {
    this.over = true;
    this.el.overlay.textContent = text;
    this.el.overlay.hidden = false;
  }

  hud(msg) {
    this.el.timeLeft.textContent = String(Math.ceil(msg.time_left - 1e-9));
    this.el.score.textContent = String(msg.score);
    if (this.el.timestep) this.el.timestep.textContent = String(msg.timestep);
  }

  // Where a "+20" pop-up goes: the serving cell next to the chef who delivered.
  findServe(before, after) {
    const terrain = this.game.layout.terrain;
    for (const p of (before || after).players) {
      const [x, y] = p.position;
      const [dx, dy] = p.orientation;
      if (terrain[y + dy] && terrain[y + dy][x + dx] === 'S') return { x: x + dx, y: y + dy };
    }
    return { x: 0, y: 0 };
  }

  chefPositions(now) {
    if (!this.prevState || !this.game) return null;
    const dur = Math.min(100, 0.6 * this.game.tick_ms);
    const a = Math.min(1, (now - this.stateAt) / dur);
    if (a >= 1) return null;
    return this.state.players.map((p, i) => {
      const q = this.prevState.players[i].position;
      return [q[0] + (p.position[0] - q[0]) * a, q[1] + (p.position[1] - q[1]) * a];
    });
  }

  frame(now) {
    if (this.board && this.state) {
      const overlays = {};
      if (this.game.you.length && now < this.markerUntil) overlays.marker = this.game.you[0];
      if (this.popup && now < this.popup.until) overlays.popup = this.popup;
      this.board.draw(this.state, this.chefPositions(now), overlays);
      const left = this.countdownEnd - now;
      const cd = this.el.countdown;
      if (left > 0 && !this.over) {
        cd.hidden = false;
        cd.textContent = String(Math.ceil(left / 1000));
      } else if (!cd.hidden) {
        cd.hidden = true;
        if (!this.over) this.onStatus('Playing');
      }
    }
    requestAnimationFrame(this.frame);
  }

  onKeyDown(e) {
    const action = KEYS[e.code];
    if (!action || e.ctrlKey || e.altKey || e.metaKey) return;
    const active = document.activeElement;
    if (active && (active.tagName === 'INPUT' || active.tagName === 'SELECT' || active.tagName === 'TEXTAREA')) return;
    if (!this.game || this.over || !this.game.you.length) return;
    e.preventDefault();
    if (e.repeat) {
      if (this.repeatSentForState) return; // at most one auto-repeat per received state
      this.repeatSentForState = true;
    }
    this.send({ type: 'action', action, repeat: e.repeat, client_ms: Date.now() });
  }
}
