// Every kind module registers itself on import; a new kind is one file and one line here.
import './classify.js';
import './retrieve.js';
import './affordance.js';
import './prototypes.js';
import './plan.js';
